// Recorded episodes (expert demonstrations, evaluation traces) and their file format.
// File: magic "SIEVDEMO", version 1, u32 episode count, then per episode: task, instruction,
// seed, perturbation text, expert speed and smoothness, image size, length T, success, and
// arrays front/wrist (T*S*S*3 u8, the observation before each action), state (T*4 f32),
// action (T*4 f32), vec_reward (T*2 f32), reward (T f32), step_success (T u8); CRC-32 last.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace sieve {
class BinaryReader;
class BinaryWriter;
}  // namespace sieve

namespace sieve::sim {

struct DemoEpisode {
  std::string task, instruction, perturbation = "none";
  uint64_t seed = 0;
  float expert_speed = 1, expert_smoothness = 0;
  int image_size = 0;
  bool success = false;
  std::vector<uint8_t> front, wrist;
  std::vector<float> state, action, vec_reward, reward;
  std::vector<uint8_t> step_success;
  int length() const { return static_cast<int>(reward.size()); }
};

// Writes atomically; throws std::runtime_error naming the file on failure and
// std::invalid_argument if an episode's arrays disagree with its length.
void write_demo_file(const std::string& path, const std::vector<DemoEpisode>& episodes);
// Reads and validates (magic, version, checksum, array sizes); throws std::runtime_error
// naming the file on any problem.
std::vector<DemoEpisode> read_demo_file(const std::string& path);

// One episode in that layout, into or out of any container (worker processes send them).
// put throws std::invalid_argument like write_demo_file; get fails through the reader.
void put_demo_episode(BinaryWriter& w, const DemoEpisode& e);
DemoEpisode get_demo_episode(BinaryReader& r);

}  // namespace sieve::sim
