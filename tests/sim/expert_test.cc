// Experts succeed, doing nothing fails, success flips exactly at each documented threshold,
// and the parallel runner gives the same results for any number of workers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "common/worker_pool.h"
#include "sim/env.h"
#include "sim/runner.h"

namespace sieve::sim {
namespace {

ControllerFactory experts() {
  return [] { return std::make_unique<ExpertController>(); };
}

struct ZeroController : Controller {
  Action act(Env&, const Observation&) override { return {0, 0, 0, 0}; }
};

std::vector<EpisodeSpec> specs(const std::vector<std::string>& tasks, int seeds, uint64_t first) {
  std::vector<EpisodeSpec> v;
  for (auto& t : tasks)
    for (int i = 0; i < seeds; ++i) {
      EpisodeSpec s;
      s.task = t;
      s.seed = first + i;
      v.push_back(s);
    }
  return v;
}

TEST(Experts, SucceedOnFixedSeeds) {
  RunOptions opt;
  opt.render = false;
  opt.workers = 2;
  auto res = run_episodes(specs(all_task_names(), 6, 500), experts(), opt);
  for (auto& r : res) EXPECT_TRUE(r.success) << r.spec.task << " seed " << r.spec.seed;
}

TEST(Experts, SlowSmoothExpertStillSucceedsWithLowerEnergy) {
  RunOptions opt;
  opt.render = false;
  auto fast = specs({"drawer-open", "goal-open-drawer"}, 3, 20);
  auto slow = fast;
  for (auto& s : slow) s.expert = {0.4, 0.5};
  auto rf = run_episodes(fast, experts(), opt), rs = run_episodes(slow, experts(), opt);
  for (size_t i = 0; i < rf.size(); ++i) {
    EXPECT_TRUE(rs[i].success);
    EXPECT_GT(rs[i].length, rf[i].length);          // slower
    EXPECT_GT(rs[i].returns[1], rf[i].returns[1]);  // safer
    EXPECT_LT(rs[i].returns[0], rf[i].returns[0]);  // less efficient
  }
}

TEST(Experts, DoNothingFails) {
  RunOptions opt;
  opt.render = false;
  opt.workers = 2;
  auto res = run_episodes(specs(all_task_names(), 1, 0),
                          [] { return std::make_unique<ZeroController>(); }, opt);
  for (auto& r : res) {
    EXPECT_FALSE(r.success) << r.spec.task;
    EXPECT_EQ(r.length, make_task(r.spec.task)->horizon());
  }
}

// The second worker renders in a worker process (sim/render_process.h): same frames too.
TEST(Runner, SameResultsForAnyWorkerCount) {
  auto s = specs({"hammer", "goal-blue-to-plate", "window-open"}, 2, 9);
  RunOptions one, two;
  one.image_size = two.image_size = 16;
  one.record = two.record = true;
  two.workers = 2;
  auto a = run_episodes(s, experts(), one), b = run_episodes(s, experts(), two);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].length, b[i].length);
    EXPECT_EQ(a[i].returns, b[i].returns);
    EXPECT_EQ(a[i].spec.task, b[i].spec.task);
    EXPECT_FALSE(a[i].trace.front.empty());
    EXPECT_EQ(a[i].trace.front, b[i].trace.front);
    EXPECT_EQ(a[i].trace.wrist, b[i].trace.wrist);
  }
}

// Demonstrations on worker processes: the same outcomes and the same recorded frames, states
// and actions as one worker; each trace reaches the callback once.
TEST(Runner, ExpertEpisodesOnWorkerProcessesMatchOneWorker) {
  if (!worker_processes_enabled()) GTEST_SKIP() << "SIEVE_EPISODE_PROCESSES=0";
  auto s = specs({"hammer", "goal-blue-to-plate", "window-open"}, 2, 9);
  s[1].exec_noise = 0.3;
  s[2].train_randomize = true;
  RunOptions one, two;
  one.image_size = two.image_size = 16;
  one.record = two.record = true;
  two.workers = 2;
  int seen = 0;
  two.on_episode = [&](EpisodeResult& r) {
    ++seen;
    EXPECT_EQ(r.trace.task, r.spec.task);
  };
  auto a = run_expert_episodes(s, one), b = run_expert_episodes(s, two);
  EXPECT_EQ(seen, static_cast<int>(s.size()));
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].instruction, b[i].instruction);
    EXPECT_EQ(a[i].success, b[i].success);
    EXPECT_EQ(a[i].length, b[i].length);
    EXPECT_EQ(a[i].returns, b[i].returns);
    EXPECT_EQ(a[i].reward_sum, b[i].reward_sum);
    EXPECT_FALSE(a[i].trace.front.empty());
    EXPECT_EQ(a[i].trace.front, b[i].trace.front);
    EXPECT_EQ(a[i].trace.wrist, b[i].trace.wrist);
    EXPECT_EQ(a[i].trace.state, b[i].trace.state);
    EXPECT_EQ(a[i].trace.action, b[i].trace.action);
    EXPECT_EQ(a[i].trace.reward, b[i].trace.reward);
  }
  std::vector<EpisodeSpec> bad = s;
  bad[1].task = "not-a-task";
  try {
    run_expert_episodes(bad, two);
    ADD_FAILURE() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not-a-task"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(pool_worker_pids().empty());
}

TEST(Runner, WorkerErrorsPropagate) {
  std::vector<EpisodeSpec> s(3);
  s[1].task = "not-a-task";
  s[0].task = s[2].task = "button-press";
  RunOptions opt;
  opt.render = false;
  opt.workers = 2;
  EXPECT_THROW(run_episodes(s, experts(), opt), std::invalid_argument);
}

// Sets one joint's position, recomputes kinematics, and reports success.
bool success_at(Env& env, const char* joint, double q) {
  int j = mj_name2id(env.model(), mjOBJ_JOINT, joint);
  env.data()->qpos[env.model()->jnt_qposadr[j]] = q;
  mj_forward(env.model(), env.data());
  return env.task().success(env.model(), env.data());
}

struct Threshold {
  const char* task;
  const char* joint;
  double value;
  bool above;  // success when q >= value (true) or q <= value (false)
};

// A controller that always commands the same motion, so the recorded labels are known.
struct ConstantController : Controller {
  Action act(Env&, const Observation&) override { return {0.2f, -0.1f, 0.05f, 1.0f}; }
};

TEST(Runner, ExecutionNoiseMovesTheHandButRecordsTheCleanAction) {
  RunOptions opt;
  opt.render = false;
  opt.record = true;
  auto clean = specs({"button-press"}, 1, 7);
  clean[0].exec_noise_rho = 0.5;
  auto noisy = clean;
  noisy[0].exec_noise = 0.3;
  auto make = [] { return std::make_unique<ConstantController>(); };
  auto rc = run_episodes(clean, make, opt), rn = run_episodes(noisy, make, opt),
       rn2 = run_episodes(noisy, make, opt);
  const auto &tc = rc[0].trace, &tn = rn[0].trace;
  ASSERT_EQ(tc.length(), tn.length());
  const float want[4] = {0.2f, -0.1f, 0.05f, 1.0f};
  for (int t = 0; t < tn.length(); ++t)
    for (int i = 0; i < 4; ++i) ASSERT_EQ(tn.action[4 * t + i], want[i]) << "step " << t;
  // The executed motion differed: the hand's path (state xyz) is not the clean one.
  double dev = 0;
  for (int t = 1; t < tn.length(); ++t)
    for (int i = 0; i < 3; ++i) dev = std::max(dev, std::fabs(double(tn.state[4 * t + i]) - tc.state[4 * t + i]));
  EXPECT_GT(dev, 0.005);
  // Seeded by the spec: the same spec gives the same path.
  EXPECT_EQ(rn2[0].trace.state, tn.state);
  // Bad parameters are refused.
  auto bad = noisy;
  bad[0].exec_noise_rho = 1.0;
  EXPECT_THROW(run_episodes(bad, make, opt), std::invalid_argument);
}

// A detour mirrors the executed x motion for its first steps (labels clean), and an episode
// recorded by its opening keeps only those steps while it runs, and succeeds, to its end.
TEST(Runner, DetoursMirrorTheMotionAndOpeningsKeepTheFirstSteps) {
  RunOptions opt;
  opt.render = false;
  opt.record = true;
  auto plain = specs({"goal-press-blue"}, 1, 11);
  auto detour = plain;
  detour[0].detour_steps = 15;
  auto make = [] { return std::make_unique<ConstantController>(); };
  const auto tp = run_episodes(plain, make, opt)[0].trace, td = run_episodes(detour, make, opt)[0].trace;
  ASSERT_GT(tp.length(), 20);
  for (int t = 0; t < td.length(); ++t) ASSERT_EQ(td.action[4 * t], 0.2f) << "step " << t;  // the clean label
  const double x0 = tp.state[0];
  EXPECT_LT(td.state[4 * 15] - x0, -0.01);  // 15 mirrored steps: the hand went the other way
  EXPECT_GT(tp.state[4 * 15] - x0, 0.01);
  EXPECT_EQ(td.state[1], tp.state[1]);
  // An opening: the expert's episode runs to its success, its trace is the first 12 steps.
  auto open = specs({"goal-press-blue"}, 1, 11);
  auto whole = run_episodes(open, experts(), opt)[0];
  open[0].record_steps = 12;
  auto head = run_episodes(open, experts(), opt)[0];
  ASSERT_TRUE(whole.success);
  EXPECT_TRUE(head.success);
  EXPECT_EQ(head.length, whole.length);
  ASSERT_EQ(head.trace.length(), 12);
  EXPECT_TRUE(std::equal(head.trace.state.begin(), head.trace.state.end(), whole.trace.state.begin()));
  EXPECT_TRUE(std::equal(head.trace.action.begin(), head.trace.action.end(), whole.trace.action.begin()));
  auto bad = open;
  bad[0].record_steps = -1;
  EXPECT_THROW(run_episodes(bad, experts(), opt), std::invalid_argument);
  bad = detour;
  bad[0].detour_steps = -2;
  EXPECT_THROW(run_episodes(bad, make, opt), std::invalid_argument);
}

TEST(Experts, MostlyRecoverFromExecutionNoise) {
  // The experts correct from where the noise left the hand: at the demonstration setting
  // (std 0.3, correlation 0.7) most episodes still succeed.
  RunOptions opt;
  opt.render = false;
  opt.workers = 2;
  auto s = specs({"button-press", "drawer-open", "goal-press-red", "faucet-open"}, 4, 900);
  for (auto& e : s) e.exec_noise = 0.3;
  auto res = run_episodes(s, experts(), opt);
  int ok = 0;
  for (auto& r : res) ok += r.success;
  EXPECT_GE(ok, 13) << ok << "/16";
}

TEST(SuccessRules, FlipExactlyAtThresholds) {
  const Threshold cases[] = {
      {"button-press", "button", 0.025, true},  {"window-open", "pane", 0.15, true},
      {"drawer-open", "drawer", 0.12, true},    {"drawer-close", "drawer", 0.02, false},
      {"hammer", "nail", 0.09, true},           {"door-open", "door", 0.9, true},
      {"faucet-open", "lever", 1.0, true},      {"faucet-close", "lever", -1.0, false},
      {"goal-press-red", "button_red", 0.01, true},
      {"goal-press-blue", "button_blue", 0.01, true},
      {"goal-open-drawer", "drawer", 0.12, true}, {"goal-close-drawer", "drawer", 0.02, false},
  };
  const double eps = 1e-6;
  for (const auto& c : cases) {
    EnvConfig cfg;
    cfg.render = false;
    Env env(c.task, cfg);
    env.reset(0);
    double in = c.above ? c.value + eps : c.value - eps;
    double out = c.above ? c.value - eps : c.value + eps;
    if (std::string(c.task) == "hammer") in = c.value + eps;  // strict '>' rule
    EXPECT_TRUE(success_at(env, c.joint, in)) << c.task;
    EXPECT_FALSE(success_at(env, c.joint, out)) << c.task;
  }
}

TEST(SuccessRules, BlockOnPlateWithinRadius) {
  EnvConfig cfg;
  cfg.render = false;
  Env env("goal-blue-to-plate", cfg);
  env.reset(0);
  const mjModel* m = env.model();
  int plate = mj_name2id(m, mjOBJ_BODY, "plate");
  int qa = m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "block_blue")];
  Vec3 p = body_pos(env.data(), plate);
  for (double r : {0.04 - 1e-6, 0.04 + 1e-6}) {
    env.data()->qpos[qa] = p[0] + r;
    env.data()->qpos[qa + 1] = p[1];
    mj_forward(env.model(), env.data());
    EXPECT_EQ(env.task().success(m, env.data()), r < 0.04) << r;
  }
  // The red block on the plate does not complete the blue instruction.
  Env red("goal-red-to-plate", cfg);
  red.reset(0);
  int qr = m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "block_red")];
  env.data()->qpos[qa] = p[0] + 0.2;
  env.data()->qpos[qr] = p[0];
  env.data()->qpos[qr + 1] = p[1];
  mj_forward(env.model(), env.data());
  EXPECT_FALSE(env.task().success(m, env.data()));
  EXPECT_TRUE(red.task().success(m, env.data()));
}

}  // namespace
}  // namespace sieve::sim
