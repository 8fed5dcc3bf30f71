// Shared fixtures of the learner tests: a tiny policy on 16x16 images and two recorded
// drawer-close expert demonstrations (the fast and the slowest style).
#pragma once
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "common/files.h"
#include "learn/dataset.h"
#include "policy/policy.h"
#include "sim/runner.h"

namespace sieve::learn {

inline policy::PolicyConfig tiny_policy_config() {
  policy::PolicyConfig c;
  c.image_size = 16;
  c.patch_size = 8;
  c.d_model = 16;
  c.num_layers = 1;
  c.num_heads = 2;
  c.prune_dim = 8;
  c.pref_embed = 8;
  c.head_hidden1 = 16;
  c.head_hidden2 = 16;
  c.vocab_size = std::max(128, task_tokenizer().size());
  return c;
}

// A fresh (emptied) folder under the test's temporary directory.
inline std::string fresh_dir(const std::string& name) {
  std::string d = ::testing::TempDir() + "/" + name;
  std::filesystem::remove_all(d);
  return d;
}

// Records two drawer-close expert episodes at 16x16 (seeds 0 and 1, styles w_eff 1 and 0)
// into a fresh folder and returns it.
inline std::string record_demos(const std::string& name) {
  std::string dir = fresh_dir(name);
  make_dirs(dir);
  sim::RunOptions opt;
  opt.record = true;
  opt.image_size = 16;
  std::vector<sim::EpisodeSpec> specs(2);
  for (int i = 0; i < 2; ++i) {
    specs[i].task = "drawer-close";
    specs[i].seed = i;
    specs[i].expert = sim::expert_style(i == 0 ? 1.0 : 0.0);
  }
  auto res = sim::run_episodes(specs, [] { return std::make_unique<sim::ExpertController>(); }, opt);
  std::vector<sim::DemoEpisode> eps;
  for (auto& r : res) eps.push_back(r.trace);
  sim::write_demo_file(dir + "/drawer-close.demo", eps);
  return dir;
}

}  // namespace sieve::learn
