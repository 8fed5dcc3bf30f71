// Recorded episodes and their demonstration file format: writing and reading. See demos.h.
#include "sim/demos.h"

#include <stdexcept>

#include "common/binio.h"

namespace sieve::sim {

namespace {
constexpr char kMagic[8] = {'S', 'I', 'E', 'V', 'D', 'E', 'M', 'O'};
constexpr uint32_t kVersion = 1;

void check(const DemoEpisode& e) {
  const size_t t = e.reward.size(), px = static_cast<size_t>(e.image_size) * e.image_size * 3;
  bool ok = e.state.size() == 4 * t && e.action.size() == 4 * t && e.vec_reward.size() == 2 * t &&
            e.step_success.size() == t &&
            ((e.front.size() == t * px && e.wrist.size() == t * px) ||
             (e.front.empty() && e.wrist.empty()));
  if (!ok) throw std::invalid_argument("demo episode of task '" + e.task + "' has inconsistent arrays");
}
}  // namespace

void put_demo_episode(BinaryWriter& w, const DemoEpisode& e) {
  check(e);
  w.put_string(e.task);
  w.put_string(e.instruction);
  w.put_string(e.perturbation);
  w.put<uint64_t>(e.seed);
  w.put<float>(e.expert_speed);
  w.put<float>(e.expert_smoothness);
  w.put<int32_t>(e.image_size);
  w.put<uint8_t>(e.success ? 1 : 0);
  w.put_vector(e.front);
  w.put_vector(e.wrist);
  w.put_vector(e.state);
  w.put_vector(e.action);
  w.put_vector(e.vec_reward);
  w.put_vector(e.reward);
  w.put_vector(e.step_success);
}

DemoEpisode get_demo_episode(BinaryReader& r) {
  DemoEpisode e;
  e.task = r.get_string();
  e.instruction = r.get_string();
  e.perturbation = r.get_string();
  e.seed = r.get<uint64_t>();
  e.expert_speed = r.get<float>();
  e.expert_smoothness = r.get<float>();
  e.image_size = r.get<int32_t>();
  e.success = r.get<uint8_t>() != 0;
  e.front = r.get_vector<uint8_t>();
  e.wrist = r.get_vector<uint8_t>();
  e.state = r.get_vector<float>();
  e.action = r.get_vector<float>();
  e.vec_reward = r.get_vector<float>();
  e.reward = r.get_vector<float>();
  e.step_success = r.get_vector<uint8_t>();
  if (e.image_size < 0 || e.image_size > 4096) r.fail("bad image size");
  try {
    check(e);
  } catch (const std::invalid_argument& ex) {
    r.fail(ex.what());
  }
  return e;
}

void write_demo_file(const std::string& path, const std::vector<DemoEpisode>& episodes) {
  BinaryWriter w(kMagic, kVersion);
  w.put<uint32_t>(static_cast<uint32_t>(episodes.size()));
  for (const auto& e : episodes) put_demo_episode(w, e);
  w.write_atomic(path);
}

std::vector<DemoEpisode> read_demo_file(const std::string& path) {
  auto r = BinaryReader::from_file(path, kMagic, kVersion);
  uint32_t n = r.get<uint32_t>();
  std::vector<DemoEpisode> out;
  out.reserve(n);
  for (uint32_t i = 0; i < n; ++i) out.push_back(get_demo_episode(r));
  if (!r.at_end()) r.fail("trailing data after the last episode");
  return out;
}

}  // namespace sieve::sim
