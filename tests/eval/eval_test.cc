// The evaluation grid on a tiny model: cells are counted and aggregated correctly, several
// reports join into one front, an untrained policy runs and resumes, the summary does not
// depend on finishing order, and lazy frames give the same episode.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <cmath>

#include "common/files.h"
#include "common/worker_pool.h"
#include "eval/controller.h"
#include "eval/episode_workers.h"
#include "eval/eval.h"
#include "policy/checkpoint.h"
#include "sim/runner.h"
#include "tests/learn/fixtures.h"

namespace sieve::eval {
namespace {

using learn::task_tokenizer;
using learn::tiny_policy_config;

EvalEpisode ep(size_t cell, int episode, bool success, int length, std::array<double, 2> returns, double kept) {
  EvalEpisode e;
  e.cell = cell;
  e.episode = episode;
  e.success = success;
  e.length = length;
  e.returns = returns;
  e.mean_kept = kept;
  return e;
}

TEST(Eval, GridCellsAndAggregation) {
  EvalGrid g;
  g.tasks = {"button-press", "hammer"};
  g.keep_ratios = {0.5, 1.0};
  g.preferences = {{"rapidly", {0.9f, 0.1f}}, {"carefully", {0.3f, 0.7f}}};
  g.episodes = 3;
  EXPECT_EQ(g.total_episodes(), 2u * 2 * 2 * 3);
  auto cells = grid_cells(g);
  ASSERT_EQ(cells.size(), 8u);
  EXPECT_EQ(cells[1].preference.label, "carefully");
  std::vector<EvalEpisode> eps = {ep(0, 0, true, 10, {5, -2}, 60), ep(0, 1, false, 20, {1, -4}, 60),
                                  ep(1, 0, true, 30, {2, -1}, 64)};
  auto r = summarize(g, eps);
  EXPECT_EQ(r.cells[0].episodes, 2);
  EXPECT_EQ(r.cells[0].successes, 1);
  EXPECT_DOUBLE_EQ(r.cells[0].returns[0], 3.0);
  EXPECT_DOUBLE_EQ(r.cells[0].returns_sd[0], std::sqrt(8.0));  // (5 - 3)^2 + (1 - 3)^2 over 2 - 1
  EXPECT_DOUBLE_EQ(r.cells[0].returns_sd[1], std::sqrt(2.0));
  EXPECT_EQ(r.cells[1].returns_sd[0], 0.0);  // one episode: no spread to give
  EXPECT_DOUBLE_EQ(r.to_json()["cells"][0]["returns_sd"]["efficiency"].get<double>(), std::sqrt(8.0));
  EXPECT_DOUBLE_EQ(r.cells[0].mean_length, 15.0);
  EXPECT_EQ(r.cells[0].failed_seeds, std::vector<uint64_t>{g.seed + 1});  // episode 1 failed
  EXPECT_TRUE(r.cells[1].failed_seeds.empty());
  EXPECT_EQ(r.to_json()["cells"][0]["failed_seeds"][0], g.seed + 1);
  ASSERT_EQ(r.fronts.size(), 4u);
  ASSERT_EQ(r.fronts[0].points.size(), 2u);  // (3,-3) and (2,-1): neither dominates
  EXPECT_NEAR(r.fronts[0].hypervolume, (3 + 30) * (-3 + 30) + (2 + 30) * (-1 + 3), 1e-9);
  EXPECT_EQ(r.to_json()["cells"].size(), 8u);
  EXPECT_EQ(r.to_json()["cells"][0]["suite"], "mw8");  // button-press
  EXPECT_NE(r.markdown().find("button-press"), std::string::npos);
  EvalGrid bad = g;
  bad.keep_ratios = {1.5};
  EXPECT_THROW(bad.validate(), std::invalid_argument);
  bad = g;
  bad.tasks = {"nope"};
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

// Neighbouring preferences are compared on pairs of episodes that ran on the same seed: each
// task's mean paired difference, then the mean over tasks with sqrt(sum var_t / n_t) / tasks.
// An episode that one cell lacks, or that ended in a policy error, pairs with nothing.
TEST(Eval, StepsBetweenPreferencesArePairedOnSeeds) {
  EvalGrid g;
  g.tasks = {"button-press", "hammer"};
  g.keep_ratios = {0.5};
  g.preferences = {{"a", {0.3f, 0.7f}}, {"b", {0.7f, 0.3f}}};
  g.episodes = 3;
  std::vector<EvalEpisode> eps = {ep(0, 0, true, 10, {1, -1}, 4), ep(0, 1, true, 10, {5, -2}, 4),
                                  ep(0, 2, true, 10, {3, -3}, 4), ep(1, 0, true, 10, {2, -1}, 4),
                                  ep(1, 1, true, 10, {7, -2}, 4),  // cell 1 lacks episode 2
                                  ep(2, 0, false, 30, {0, 0}, 4), ep(2, 1, false, 30, {0, 0}, 4),
                                  ep(2, 2, false, 30, {0, 0}, 4), ep(3, 0, true, 10, {3, -1}, 4),
                                  ep(3, 1, true, 10, {5, -1}, 4), ep(3, 2, true, 10, {9, -9}, 4)};
  eps.back().policy_error = true;
  const auto r = summarize(g, eps);
  ASSERT_EQ(r.steps.size(), 1u);
  const auto& s = r.steps[0];
  EXPECT_EQ(s.from, "a");
  EXPECT_EQ(s.to, "b");
  EXPECT_EQ(s.pairs, 4);
  EXPECT_EQ(s.tasks, 2);
  EXPECT_DOUBLE_EQ(s.mean[0], (1.5 + 4.0) / 2);        // button-press: 1, 2; hammer: 3, 5
  EXPECT_DOUBLE_EQ(s.se[0], std::sqrt(0.5 / 2 + 2.0 / 2) / 2);
  EXPECT_DOUBLE_EQ(s.mean[1], -0.5);                   // 0, 0 and -1, -1: no spread
  EXPECT_DOUBLE_EQ(s.se[1], 0.0);
  const auto j = r.to_json();
  ASSERT_EQ(j["preference_steps"].size(), 1u);
  EXPECT_DOUBLE_EQ(j["preference_steps"][0]["efficiency"]["mean"].get<double>(), 2.75);
  EXPECT_EQ(j["preference_steps"][0]["pairs"], 4);
  const std::string md = r.markdown();
  EXPECT_NE(md.find("| " + s.perturbation + " | 0.50 | a → b | 4 | +2.75 ± 0.56 | -0.50 ± 0.00 |"), std::string::npos) << md;
  g.preferences.resize(1);
  const auto one = summarize(g, {ep(0, 0, true, 10, {1, -1}, 4)});
  EXPECT_TRUE(one.steps.empty());
  EXPECT_FALSE(one.to_json().contains("preference_steps"));
  EXPECT_EQ(one.markdown().find("Steps between"), std::string::npos);
}

// Several reports' cells join into one front per (task, perturbation, keep ratio): two
// single-point reports give the front of both points, with their hypervolume.
TEST(Eval, PolicyErrorsAreCountedApartFromFailures) {
  EvalGrid g;
  g.tasks = {"drawer-close"};
  g.episodes = 3;
  std::vector<EvalEpisode> eps = {ep(0, 0, true, 10, {1, -1}, 4), ep(0, 1, false, 30, {3, -3}, 4),
                                  ep(0, 2, false, 0, {0, 0}, 0)};
  eps[2].policy_error = true;
  eps[2].error = "HTTP 500";
  auto r = summarize(g, eps);
  EXPECT_EQ(r.cells[0].episodes, 2);
  EXPECT_EQ(r.cells[0].successes, 1);
  EXPECT_EQ(r.cells[0].policy_errors, 1);
  EXPECT_EQ(r.policy_errors(), 1);
  EXPECT_DOUBLE_EQ(r.cells[0].returns[0], 2.0);  // the error's zeros are not averaged in
  EXPECT_EQ(r.cells[0].failed_seeds, std::vector<uint64_t>{g.seed + 1});
  EXPECT_EQ(r.to_json()["policy_errors"], 1);
  const std::string md = r.markdown();
  EXPECT_NE(md.find("1 episode(s) ended with a policy error"), std::string::npos) << md;
  EXPECT_NE(md.find("| policy errors | 1 |"), std::string::npos) << md;
  EXPECT_EQ(summarize(g, {eps[0]}).markdown().find("policy error"), std::string::npos);
}

TEST(Eval, JoinFrontsOfSeveralReports) {
  EvalGrid g;
  g.tasks = {"button-press"};
  g.preferences = {{"1,0", {1.f, 0.f}}};
  auto a = summarize(g, {ep(0, 0, true, 10, {3, -3}, 60)});
  g.preferences = {{"0,1", {0.f, 1.f}}};
  auto b = summarize(g, {ep(0, 0, true, 10, {2, -1}, 60)});
  auto f = join_fronts({{"eff", a.to_json()}, {"safe", b.to_json()}});
  ASSERT_EQ(f.size(), 1u);
  EXPECT_EQ(f[0].task, "button-press");
  EXPECT_EQ(f[0].labels, (std::vector<std::string>{"eff:1,0", "safe:0,1"}));
  EXPECT_NEAR(f[0].hypervolume, (3 + 30) * (-3 + 30) + (2 + 30) * (-1 + 3), 1e-9);  // as one report's front
  EXPECT_GT(f[0].hypervolume, a.fronts[0].hypervolume);
  // a lone report gives back its own front
  auto self = join_fronts({{"eff", a.to_json()}});
  EXPECT_DOUBLE_EQ(self[0].hypervolume, a.fronts[0].hypervolume);
  EXPECT_DOUBLE_EQ(self[0].expected_utility, a.fronts[0].expected_utility);
  EXPECT_THROW(join_fronts({{"x", nlohmann::json::object()}}), std::invalid_argument);
  auto broken = a.to_json();
  broken["cells"][0].erase("returns");
  EXPECT_THROW(join_fronts({{"x", broken}}), std::invalid_argument);
}

TEST(Eval, RunsAnUntrainedPolicyAndResumes) {
  auto cfg = tiny_policy_config();
  cfg.vocab_size = std::max(cfg.vocab_size, task_tokenizer().size());
  policy::Policy p(cfg, 3);
  auto tok = task_tokenizer();
  EvalGrid g;
  g.tasks = {"drawer-close"};
  g.keep_ratios = {0.5};
  g.episodes = 2;
  g.workers = 2;
  std::vector<EvalEpisode> seen;
  // 16x16 policy on 16x16 renders
  auto r = evaluate(p, tok, g, {}, [&](const EvalEpisode& e) { seen.push_back(e); });
  EXPECT_EQ(seen.size(), 2u);
  EXPECT_EQ(r.cells[0].episodes, 2);
  EXPECT_NEAR(r.cells[0].mean_kept_tokens, 4.0, 1e-9);  // 8 patches, keep 0.5
  // Resuming with one episode done runs only the other.
  std::vector<EvalEpisode> again;
  auto r2 = evaluate(p, tok, g, {seen[0]}, [&](const EvalEpisode& e) { again.push_back(e); });
  ASSERT_EQ(again.size(), 1u);
  EXPECT_NE(again[0].episode, seen[0].episode);
  EXPECT_EQ(r2.cells[0].episodes, 2);
  EXPECT_EQ(r2.cells[0].returns, r.cells[0].returns);  // deterministic policy and seeds
}

// What reproduce's validation gate compares: the successes of every cell of a report.
TEST(Eval, ReportSuccessesSumsEveryCell) {
  const std::string f = ::testing::TempDir() + "/report_successes.json";
  write_file_atomic(f, R"({"cells": [{"task": "a", "successes": 27}, {"task": "b", "successes": 3}]})");
  EXPECT_EQ(report_successes(f), 30);
  write_file_atomic(f, R"({"cells": [{"task": "a"}]})");
  EXPECT_THROW(report_successes(f), std::runtime_error);
  EXPECT_THROW(report_successes(f + ".missing"), std::runtime_error);
}

// The means do not depend on the order in which workers finished their episodes.
TEST(Eval, SummaryIsTheSameForAnyFinishingOrder) {
  EvalGrid g;
  g.tasks = {"drawer-close"};
  g.keep_ratios = {0.5};
  g.episodes = 3;
  std::vector<EvalEpisode> eps = {ep(0, 0, true, 10, {0.1, -0.1}, 4),
                                  ep(0, 1, true, 20, {0.2, -0.2}, 4),
                                  ep(0, 2, false, 30, {0.3, -0.3}, 4)};
  auto forward = summarize(g, eps);
  std::reverse(eps.begin(), eps.end());
  auto backward = summarize(g, eps);
  EXPECT_EQ(forward.cells[0].returns, backward.cells[0].returns);  // bits, not approximately
  EXPECT_EQ(forward.cells[0].failed_seeds, backward.cells[0].failed_seeds);
  EXPECT_EQ(forward.cells[0].successes, 2);
}

// With lazy frames the env renders only at the steps where the policy plans a chunk, and the
// episode is the same as with a frame rendered at every step.
TEST(Eval, LazyFramesGiveTheSameEpisode) {
  auto cfg = tiny_policy_config();
  auto tok = task_tokenizer();
  cfg.vocab_size = std::max(cfg.vocab_size, tok.size());
  policy::Policy p(cfg, 7);
  auto run = [&](bool lazy, long* frames) {
    sim::EnvConfig ec;
    ec.image_size = cfg.image_size;
    ec.lazy_images = lazy;
    sim::Env env("drawer-close", ec);
    PolicyRunConfig rc;
    rc.exec_steps = 2;
    PolicyController ctl(p, tok, rc);
    sim::EpisodeSpec spec;
    spec.task = "drawer-close";
    spec.seed = 11;
    auto res = sim::run_episode(env, ctl, spec, false);
    *frames = env.frames_rendered();
    return std::make_pair(res, env.physics_state());
  };
  long eager_frames = 0, lazy_frames = 0;
  auto [eager, eager_state] = run(false, &eager_frames);
  auto [lazy, lazy_state] = run(true, &lazy_frames);
  ASSERT_GT(eager.length, 10);
  EXPECT_EQ(lazy.length, eager.length);
  EXPECT_EQ(lazy.success, eager.success);
  EXPECT_EQ(lazy.returns, eager.returns);
  EXPECT_EQ(lazy_state, eager_state);
  EXPECT_EQ(eager_frames, 1 + eager.length);           // reset plus every step
  EXPECT_EQ(lazy_frames, (eager.length + 1) / 2);      // one per planned chunk of two
  // A policy never reads frames that were not rendered.
  sim::EnvConfig blind;
  blind.image_size = cfg.image_size;
  blind.render = false;
  sim::Env env("drawer-close", blind);
  PolicyController ctl(p, tok, PolicyRunConfig{});
  sim::EpisodeSpec spec;
  spec.task = "drawer-close";
  EXPECT_THROW(sim::run_episode(env, ctl, spec, false), std::logic_error);
}

}  // namespace
}  // namespace sieve::eval

namespace sieve::eval {
namespace {

using learn::task_tokenizer;
using learn::tiny_policy_config;

// An episode worker process killed with SIGKILL mid-run is restarted and its episode runs
// again elsewhere: every episode is counted once, and the report equals a one-worker run.
TEST(EpisodeWorkers, AKilledWorkerIsRestartedAndNoEpisodeIsLostOrCountedTwice) {
  if (!worker_processes_enabled()) GTEST_SKIP() << "SIEVE_EPISODE_PROCESSES=0";
  auto cfg = tiny_policy_config();
  auto tok = task_tokenizer();
  cfg.vocab_size = std::max(cfg.vocab_size, tok.size());
  policy::Policy p(cfg, 5);
  EvalGrid g;
  g.tasks = {"drawer-close", "button-press"};
  g.keep_ratios = {0.5};
  g.episodes = 4;
  g.workers = 1;
  auto one = evaluate(p, tok, g);
  g.workers = 2;
  std::vector<std::pair<size_t, int>> seen;
  int killed = 0;
  auto two = evaluate(p, tok, g, {}, [&](const EvalEpisode& e) {
    seen.push_back({e.cell, e.episode});
    if (killed == 0)
      for (int pid : pool_worker_pids()) killed += ::kill(pid, SIGKILL) == 0;
  });
  EXPECT_GE(killed, 1);
  std::sort(seen.begin(), seen.end());
  EXPECT_EQ(seen.size(), 8u);
  EXPECT_TRUE(std::adjacent_find(seen.begin(), seen.end()) == seen.end());  // none twice
  ASSERT_EQ(two.cells.size(), one.cells.size());
  for (size_t c = 0; c < one.cells.size(); ++c) {
    EXPECT_EQ(two.cells[c].episodes, 4);
    EXPECT_EQ(two.cells[c].successes, one.cells[c].successes);
    EXPECT_EQ(two.cells[c].returns, one.cells[c].returns);  // bits: the same episodes
  }
  EXPECT_TRUE(pool_worker_pids().empty());  // every worker reaped
}

// An error inside a worker (here a policy the workers cannot load) ends the run with a
// message instead of hanging.
TEST(EpisodeWorkers, AWorkerErrorEndsTheRunWithItsMessage) {
  if (!worker_processes_enabled()) GTEST_SKIP() << "SIEVE_EPISODE_PROCESSES=0";
  EpisodeJob j;
  j.task = "drawer-close";
  j.perturbation = "none";
  try {
    run_in_worker_processes(::testing::TempDir() + "/no-such.ckpt", {j, j}, 2, [](size_t, const EpisodeOutcome&) {});
    ADD_FAILURE() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot load the policy"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace sieve::eval
