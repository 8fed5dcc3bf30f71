// The same bytes on any x86-64 machine: hashes of what each stage of the recipe produces,
// made on one machine and committed (tests/golden/golden.json), compared here. The stages run
// in pipeline order — a frame of every task (both cameras, one perturbation each), a 56-episode
// evaluation of the shipped policy, 200 BC steps, 2 GRPO iterations — so the first one that
// fails on a machine is where its results diverge (the renderer, physics and the forward, or
// the training kernels). When one fails, find the cause and fix it; the hashes are not to be
// remade to make a machine pass. SIEVE_GOLDEN_UPDATE=1 writes the file anew (after a change
// that is meant to change results, e.g. a benchmark change), and says so.
#include <gtest/gtest.h>
#include <omp.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "common/binio.h"
#include "common/files.h"
#include "common/paths.h"
#include "eval/eval.h"
#include "learn/bc.h"
#include "learn/grpo.h"
#include "policy/checkpoint.h"
#include "sim/env.h"
#include "sim/runner.h"
#include "sim/task.h"

namespace sieve {
namespace {

const std::string kGoldenPath = std::string(SIEVE_SOURCE_DIR) + "/tests/golden/golden.json";

std::string hex(uint32_t v) {
  char buf[9];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}
std::string hash_of(const void* p, size_t n) { return hex(crc32_of(p, n)); }
std::string hash_of(const std::string& s) { return hash_of(s.data(), s.size()); }
std::string weights_hash(const policy::Policy& p) {
  const auto& v = p.params().values();
  return hash_of(v.data(), v.size() * sizeof(float));
}

bool updating() {
  const char* v = std::getenv("SIEVE_GOLDEN_UPDATE");
  return v && std::string(v) == "1";
}

nlohmann::json& golden() {
  static nlohmann::json g = [] {
    if (!std::filesystem::exists(kGoldenPath)) return nlohmann::json::object();
    return nlohmann::json::parse(read_file(kGoldenPath));
  }();
  return g;
}

// Compares (or, when updating, records) one stage's hashes.
void check_stage(const std::string& stage, const nlohmann::json& got) {
  if (updating()) {
    golden()[stage] = got;
    write_file_atomic(kGoldenPath, golden().dump(2) + "\n");
    std::printf("SIEVE_GOLDEN_UPDATE=1: wrote stage '%s' to %s\n", stage.c_str(), kGoldenPath.c_str());
    return;
  }
  ASSERT_TRUE(golden().contains(stage)) << "no golden hashes for stage '" << stage << "' in " << kGoldenPath;
  EXPECT_EQ(golden()[stage], got) << "stage '" << stage << "' gives other bytes on this machine than on the one "
                                  << "that made " << kGoldenPath << ": expected " << golden()[stage].dump()
                                  << ", got " << got.dump();
}

const std::string& shipped() {
  static const std::string p = sieve_path("models/default.ckpt");
  return p;
}

// The shipped policy's stage I (the start of its stage II), where GRPO starts in the recipe.
const std::string& stage1() {
  static const std::string p = sieve_path("models/stage1.ckpt");
  return p;
}

// 1. The renderer: both cameras of every task at 64x64, each task under one perturbation.
TEST(Golden, AFrameOfEveryTask) {
  const std::vector<std::string> kinds = {"light:3", "background:3", "layout:3", "camera:3", "distractor:3"};
  nlohmann::json got = nlohmann::json::object();
  const auto tasks = sim::all_task_names();
  for (size_t i = 0; i < tasks.size(); ++i) {
    sim::EnvConfig ec;
    ec.perturb = sim::Perturbation::parse(kinds[i % kinds.size()]);
    sim::Env env(tasks[i], ec);
    const sim::Observation& o = env.reset(7000 + i);
    ASSERT_TRUE(o.images);
    got[tasks[i]] = {{"perturbation", kinds[i % kinds.size()]}, {"front", hash_of(o.front.data(), o.front.size())},
                     {"wrist", hash_of(o.wrist.data(), o.wrist.size())}};
  }
  check_stage("frames", got);
}

// 2. Physics, the controller and the forward: the shipped policy's 56-episode evaluation.
TEST(Golden, AnEvaluationOfTheShippedPolicy) {
  const auto ck = policy::load_checkpoint(shipped());
  const policy::Policy pol = ck.make_policy();
  eval::EvalGrid g;
  g.tasks = sim::all_task_names();
  g.keep_ratios = {0.5};
  g.episodes = 4;
  g.seed = 5000000;
  g.workers = 2;
  const eval::EvalReport rep = eval::evaluate(pol, ck.tokenizer, g);
  const std::string j = rep.to_json().dump();
  long ok = 0;
  for (const auto& c : rep.cells) ok += c.successes;
  check_stage("eval_56", {{"report", hash_of(j)}, {"successes", ok}});
}

// Four tasks' expert demonstrations (two styles each, training randomisation) at 64x64.
std::string golden_demos() {
  const std::string dir = ::testing::TempDir() + "/golden_demos";
  std::filesystem::remove_all(dir);
  make_dirs(dir);
  std::vector<sim::EpisodeSpec> specs;
  for (const std::string t : {"drawer-open", "hammer", "goal-press-red", "window-open"})
    for (int i = 0; i < 2; ++i) {
      sim::EpisodeSpec s;
      s.task = t;
      s.seed = 8000 + i;
      s.train_randomize = true;
      s.expert = sim::expert_style(i == 0 ? 0.9 : 0.1);
      specs.push_back(s);
    }
  sim::RunOptions opt;
  opt.record = true;
  opt.workers = 2;
  std::map<std::string, std::vector<sim::DemoEpisode>> by_task;
  for (auto& r : sim::run_expert_episodes(specs, opt)) by_task[r.spec.task].push_back(std::move(r.trace));
  for (auto& [task, eps] : by_task) sim::write_demo_file(dir + "/" + task + ".demo", eps);
  return dir;
}

// A shipped config with some keys replaced.
nlohmann::json config_with(const std::string& rel, const nlohmann::json& over) {
  auto j = nlohmann::json::parse(read_file(sieve_path(rel)));
  j.update(over);
  return j;
}

// The weights of a finished run's final.ckpt, as a stage's hashes; the run's folder is fresh.
template <typename Train>
nlohmann::json trained(const std::string& name, Train train) {
  const std::string run = ::testing::TempDir() + "/" + name;
  std::filesystem::remove_all(run);
  return {{"weights", weights_hash(policy::load_checkpoint(train(run)).make_policy())}};
}

// 3. The training kernels: 200 BC steps of the shipped model's shape from its seed.
TEST(Golden, TwoHundredBcSteps) {
  const auto cfg = learn::BcConfig::from_json(config_with(
      "configs/bc_default.json",
      {{"demos", golden_demos()}, {"steps", 200}, {"warmup", 20}, {"ckpt_every", 1000}, {"eval_episodes", 0}, {"workers", 2}}));
  check_stage("bc_200", trained("golden_bc", [&](const std::string& run) { return learn::train_bc(cfg, run, true); }));
}

// The same 200 steps on 1 and on 3 threads: a batch splits into batch_parts parts whatever
// the thread count, so a machine with other cores than the golden one's gets the same bytes.
TEST(Golden, BcStepsAreTheSameOnOneAndThreeThreads) {
  if (updating()) GTEST_SKIP() << "updating the golden file";
  const auto cfg = learn::BcConfig::from_json(config_with(
      "configs/bc_default.json",
      {{"demos", golden_demos()}, {"steps", 200}, {"warmup", 20}, {"ckpt_every", 1000}, {"eval_episodes", 0}, {"workers", 2}}));
  const int before = omp_get_max_threads();
  for (int threads : {1, 3}) {
    omp_set_num_threads(threads);
    const auto got = trained("golden_bc_threads", [&](const std::string& run) { return learn::train_bc(cfg, run, true); });
    omp_set_num_threads(before);
    ASSERT_TRUE(golden().contains("bc_200"));
    EXPECT_EQ(golden()["bc_200"], got) << "200 BC steps on " << threads << " thread(s) give other weights";
  }
}

// 4. Rollouts and the clipped update: 2 GRPO iterations from the shipped policy's stage I.
TEST(Golden, TwoGrpoIterations) {
  const auto cfg = learn::GrpoConfig::from_json(config_with(
      "configs/grpo_default.json", {{"init", stage1()}, {"iterations", 2}, {"groups_per_iter", 2}, {"group_size", 4},
                                    {"minibatch", 16}, {"dynamic_filter", false}, {"tasks", {"hammer", "goal-press-blue"}},
                                    {"workers", 2}}));
  check_stage("grpo_2", trained("golden_grpo", [&](const std::string& run) { return learn::train_grpo(cfg, run, true); }));
}

}  // namespace
}  // namespace sieve
