// Environment behaviour: determinism, perturbations, success thresholds, errors.
#include <gtest/gtest.h>

#include <signal.h>

#include <thread>

#include "common/files.h"
#include "sim/demos.h"
#include "sim/env.h"
#include "sim/render_process.h"
#include "sim/runner.h"

namespace sieve::sim {
namespace {

EnvConfig cfg(bool render = true, const std::string& perturb = "none") {
  EnvConfig c;
  c.render = render;
  c.image_size = 32;
  c.perturb = Perturbation::parse(perturb);
  return c;
}

// Runs `steps` expert steps and returns the physics state and the last frame.
std::pair<std::vector<double>, std::vector<uint8_t>> rollout(Env& env, uint64_t seed, int steps) {
  env.reset(seed);
  for (int i = 0; i < steps && !env.done(); ++i) env.step(env.expert_action({}));
  return {env.physics_state(), env.observation().front};
}

TEST(Env, SameSeedSamePixelsAndStates) {
  Env a("hammer", cfg()), b("hammer", cfg());
  auto ra = rollout(a, 7, 30), rb = rollout(b, 7, 30);
  EXPECT_EQ(ra.first, rb.first);
  EXPECT_EQ(ra.second, rb.second);
  auto rc = rollout(a, 8, 30);
  EXPECT_NE(ra.first, rc.first);
}

TEST(Env, DeterministicAcrossThreads) {
  std::pair<std::vector<double>, std::vector<uint8_t>> r1, r2, r0;
  {
    Env e("goal-red-to-plate", cfg());
    r0 = rollout(e, 3, 25);
  }
  std::thread t1([&] {
    Env e("goal-red-to-plate", cfg());
    r1 = rollout(e, 3, 25);
  });
  std::thread t2([&] {
    Env e("goal-red-to-plate", cfg());
    r2 = rollout(e, 3, 25);
  });
  t1.join();
  t2.join();
  EXPECT_EQ(r0.first, r1.first);
  EXPECT_EQ(r1.first, r2.first);
  EXPECT_EQ(r0.second, r1.second);
  EXPECT_EQ(r1.second, r2.second);
  EXPECT_FALSE(r1.second.empty());
}

// Both views, every step: the pixels an Env renders in a worker process are the bytes it
// renders in process, under each perturbation (they edit lights, materials, bodies, camera).
// Lazy frames: reset and step leave the frames stale until asked for; the frame asked for is
// the one an eager env renders at that step.
TEST(Env, LazyFramesAreTheEagerOnes) {
  EnvConfig lazy_cfg = cfg();
  lazy_cfg.lazy_images = true;
  Env eager("button-press", cfg()), lazy("button-press", lazy_cfg);
  eager.reset(5);
  EXPECT_FALSE(lazy.reset(5).images);
  for (int i = 0; i < 6; ++i) {
    Action a{0.3f, -0.2f, -0.5f, 1.0f};
    eager.step(a);
    lazy.step(a);
    if (i % 3 != 2) continue;
    ASSERT_FALSE(lazy.observation().images);
    const Observation& o = lazy.observe_images();
    ASSERT_TRUE(o.images);
    EXPECT_EQ(o.front, eager.observation().front) << i;
    EXPECT_EQ(o.wrist, eager.observation().wrist) << i;
  }
  EXPECT_EQ(eager.frames_rendered(), 7);
  EXPECT_EQ(lazy.frames_rendered(), 2);
}

TEST(Env, WorkerProcessRendersTheSamePixels) {
  for (const char* p : {"none", "light:3", "background:3", "layout:3", "camera:3", "distractor:5"}) {
    SCOPED_TRACE(p);
    Env local("goal-red-to-plate", cfg(true, p));
    std::unique_ptr<Env> remote;
    {
      RenderInWorkerProcess on;
      ASSERT_TRUE(render_in_worker_process());
      remote = std::make_unique<Env>("goal-red-to-plate", cfg(true, p));
    }
    EXPECT_FALSE(render_in_worker_process());
    for (uint64_t seed : {3, 4}) {
      local.reset(seed);
      remote->reset(seed);
      for (int i = 0; i < 12 && !local.done(); ++i) {
        ASSERT_EQ(local.observation().front, remote->observation().front) << "seed " << seed << " step " << i;
        ASSERT_EQ(local.observation().wrist, remote->observation().wrist) << "seed " << seed << " step " << i;
        local.step(local.expert_action({}));
        remote->step(remote->expert_action({}));
      }
      EXPECT_EQ(local.physics_state(), remote->physics_state());
    }
    EXPECT_EQ(local.render_camera("front", 48), remote->render_camera("front", 48));
  }
}

// A worker that dies is an error on the next frame, not a hang or a crash; the next Env
// starts a fresh worker.
TEST(Env, DeadRenderWorkerIsAnError) {
  RenderInWorkerProcess on;
  auto env = std::make_unique<Env>("drawer-close", cfg());
  int pid = render_worker_pid();
  ASSERT_GT(pid, 0);
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  try {
    env->reset(1);
    FAIL() << "reset rendered through a dead worker";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("render worker"), std::string::npos) << e.what();
  }
  EXPECT_EQ(render_worker_pid(), -1);
  env.reset();
  Env fresh("drawer-close", cfg());
  EXPECT_GT(render_worker_pid(), 0);
  EXPECT_NE(render_worker_pid(), pid);
  fresh.reset(1);
  EXPECT_FALSE(fresh.observation().front.empty());
}

TEST(Env, ObservationShapes) {
  Env e("drawer-open", cfg());
  const auto& o = e.reset(0);
  EXPECT_EQ(o.size, 32);
  EXPECT_EQ(o.front.size(), 32u * 32 * 3);
  EXPECT_EQ(o.wrist.size(), 32u * 32 * 3);
  EXPECT_NEAR(o.state[0], 0.0, 0.01);
  EXPECT_NEAR(o.state[1], 0.5, 0.01);
  EXPECT_NEAR(o.state[2], 0.2, 0.01);
  EXPECT_NEAR(o.state[3], 1.0, 0.01);  // open
  EXPECT_NE(o.front, o.wrist);
  EXPECT_EQ(e.render_camera("front", 128).size(), 128u * 128 * 3);
  EXPECT_THROW(e.render_camera("top", 64), std::invalid_argument);
}

TEST(Env, ActionMovesAtMostOneCentimetre) {
  Env e("button-press", cfg(false));
  e.reset(0);
  Vec3 p0 = e.tcp();
  for (int i = 0; i < 10; ++i) {
    Vec3 before = e.tcp();
    e.step({5.0f, 0, 0, 0});  // clipped to 1
    EXPECT_LT(e.tcp()[0] - before[0], 0.0125);
  }
  for (int i = 0; i < 10; ++i) e.step({0, 0, 0, 0});  // the weld catches up with the target
  Vec3 p1 = e.tcp();
  EXPECT_NEAR(p1[0] - p0[0], 0.10, 0.003);
  EXPECT_NEAR(p1[1] - p0[1], 0.0, 0.003);
}

TEST(Env, VisualPerturbationsChangePixelsNotPhysics) {
  Env base("door-open", cfg());
  auto r0 = rollout(base, 11, 40);
  for (const char* p : {"light:4", "background:3", "camera:5", "distractor:5", "light:2,background:5,camera:1,distractor:3"}) {
    Env pert("door-open", cfg(true, p));
    auto r1 = rollout(pert, 11, 40);
    EXPECT_EQ(r0.first, r1.first) << p;
    EXPECT_NE(r0.second, r1.second) << p;
  }
}

TEST(Env, LayoutPerturbationMovesObjectsAndAddsDistractors) {
  Env base("faucet-open", cfg(false)), moved("faucet-open", cfg(false, "layout:5"));
  base.reset(5);
  moved.reset(5);
  int faucet = mj_name2id(base.model(), mjOBJ_BODY, "faucet");
  double x0 = base.model()->body_pos[3 * faucet], x1 = moved.model()->body_pos[3 * faucet];
  double y1 = moved.model()->body_pos[3 * faucet + 1];
  // Outside the training range x in [-0.1, 0.1] or y in [0.76, 0.84].
  EXPECT_TRUE(std::fabs(x1) > 0.1 || y1 < 0.76 || y1 > 0.84) << x0 << " " << x1 << " " << y1;
  int dis = mj_name2id(moved.model(), mjOBJ_BODY, "distractor0");
  EXPECT_GT(moved.model()->body_pos[3 * dis + 2], 0.0);
  EXPECT_LT(base.model()->body_pos[3 * dis + 2], -1.0);
  // reset without the perturbation restores everything
  Env again("faucet-open", cfg(false));
  again.reset(5);
  EXPECT_EQ(again.model()->body_pos[3 * faucet], x0);
}

// The distractor kind is layout's distractors alone: the same spots, the task's objects left
// where training puts them, and no collisions, so the arm can pass through them.
TEST(Env, DistractorPerturbationPlacesLayoutsObjectsWithoutMovingTheTask) {
  Env base("faucet-open", cfg(false)), layout("faucet-open", cfg(false, "layout:5")),
      dis("faucet-open", cfg(false, "distractor:5"));
  for (Env* e : {&base, &layout, &dis}) e->reset(5);
  const mjModel* m = dis.model();
  int faucet = mj_name2id(m, mjOBJ_BODY, "faucet");
  for (int c = 0; c < 3; ++c) EXPECT_EQ(m->body_pos[3 * faucet + c], base.model()->body_pos[3 * faucet + c]);
  for (int i = 0; i < 4; ++i) {
    int b = mj_name2id(m, mjOBJ_BODY, ("distractor" + std::to_string(i)).c_str());
    ASSERT_GE(b, 0);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(m->body_pos[3 * b + c], layout.model()->body_pos[3 * b + c]) << i;
    EXPECT_GT(m->body_pos[3 * b + 2], 0.0) << i;
    int g = m->body_geomadr[b];
    EXPECT_EQ(m->geom_contype[g], 0) << i;
    EXPECT_EQ(m->geom_conaffinity[g], 0) << i;
    EXPECT_NE(layout.model()->geom_contype[g], 0) << i;  // layout's distractors still collide
  }
  // fewer objects at lower severity: ceil(4 s / 5)
  Env one("faucet-open", cfg(false, "distractor:1"));
  one.reset(5);
  int d1 = mj_name2id(one.model(), mjOBJ_BODY, "distractor1");
  EXPECT_LT(one.model()->body_pos[3 * d1 + 2], -1.0);
  int d0 = mj_name2id(base.model(), mjOBJ_BODY, "distractor0");
  EXPECT_LT(base.model()->body_pos[3 * d0 + 2], -1.0);
}

TEST(Env, GoalSuiteScenesIdenticalAcrossInstructions) {
  std::vector<uint8_t> first;
  std::vector<std::string> instructions;
  for (const auto& t : task_names("goal")) {
    Env e(t, cfg());
    e.reset(42);
    if (first.empty()) first = e.observation().front;
    EXPECT_EQ(first, e.observation().front) << t;
    instructions.push_back(e.instruction());
  }
  EXPECT_GE(instructions.size(), 6u);
  std::sort(instructions.begin(), instructions.end());
  EXPECT_EQ(std::unique(instructions.begin(), instructions.end()), instructions.end());
}

TEST(Env, TrainRandomizationIsDistinctAndSeeded) {
  EnvConfig c = cfg();
  c.train_randomize = true;
  Env a("button-press", c), b("button-press", c), plain("button-press", cfg());
  a.reset(3);
  b.reset(3);
  plain.reset(3);
  EXPECT_EQ(a.observation().front, b.observation().front);
  EXPECT_NE(a.observation().front, plain.observation().front);
  int table = mj_name2id(a.model(), mjOBJ_GEOM, "table");
  std::string mat = mj_id2name(a.model(), mjOBJ_MATERIAL, a.model()->geom_matid[table]);
  EXPECT_EQ(mat.rfind("table_train", 0), 0u);
  Env ev("button-press", cfg(true, "background:4"));
  ev.reset(3);
  std::string emat = mj_id2name(ev.model(), mjOBJ_MATERIAL, ev.model()->geom_matid[table]);
  EXPECT_EQ(emat.rfind("table_eval", 0), 0u);
}

TEST(Env, RewardsFollowTheFormulas) {
  Env e("drawer-close", cfg(false));
  e.reset(1);
  auto r1 = e.step({0, 0, 0, 0});
  EXPECT_NEAR(r1.vec_reward[1], 0.0, 1e-12);  // no motion, no energy or jerk
  auto r2 = e.step({1, 0, 0, 0});
  // energy 1 * 0.1, jerk (1 - 0 + 0)^2 * 0.05
  EXPECT_NEAR(r2.vec_reward[1], -0.15, 1e-9);
  auto r3 = e.step({1, 0, 0, 0});
  // energy 0.1, jerk (1 - 2 + 0)^2 * 0.05
  EXPECT_NEAR(r3.vec_reward[1], -0.15, 1e-9);
  auto r4 = e.step({1, 0, 0, 0});
  EXPECT_NEAR(r4.vec_reward[1], -0.1, 1e-9);
  EXPECT_GE(r4.reward, 0.0);
  EXPECT_LE(r4.reward, 10.0);
}

TEST(Env, BadInputAndMisuse) {
  EXPECT_THROW(Env("no-such-task", cfg()), std::invalid_argument);
  EnvConfig bad = cfg();
  bad.image_size = 4;
  EXPECT_THROW(Env("hammer", bad), std::invalid_argument);
  Env e("button-press", cfg(false));
  e.reset(0);
  EXPECT_THROW(e.step({NAN, 0, 0, 0}), std::invalid_argument);
  EXPECT_THROW(e.step({0, INFINITY, 0, 0}), std::invalid_argument);
  EXPECT_THROW(e.reset(0, 99), std::invalid_argument);
  while (!e.done()) e.step({0, 0, 0, 0});
  EXPECT_THROW(e.step({0, 0, 0, 0}), std::logic_error);
}

TEST(Perturbation, ParseAndErrors) {
  auto p = Perturbation::parse("camera:2,light:3");
  EXPECT_EQ(p.severity(PerturbKind::kLight), 3);
  EXPECT_EQ(p.severity(PerturbKind::kCamera), 2);
  EXPECT_EQ(p.severity(PerturbKind::kLayout), 0);
  EXPECT_EQ(p.to_string(), "light:3+camera:2");
  EXPECT_EQ(Perturbation::parse(p.to_string()).to_string(), p.to_string());  // round trip
  EXPECT_EQ(Perturbation::parse("camera:2+light:3").to_string(), "light:3+camera:2");
  EXPECT_EQ(Perturbation::parse("distractor:4+light:1").to_string(), "light:1+distractor:4");
  EXPECT_EQ(Perturbation::parse("distractor:4").severity(PerturbKind::kDistractor), 4);
  EXPECT_TRUE(Perturbation::parse("none").empty());
  for (const char* bad : {"fog:2", "light:0", "light:6", "light:x", "light:3,light:2", "light:33"})
    EXPECT_THROW(Perturbation::parse(bad), std::invalid_argument) << bad;
  try {
    Perturbation::parse("fog:1");
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("background"), std::string::npos);
  }
}

TEST(Tasks, RegistryAndErrors) {
  EXPECT_EQ(task_names("mw8").size(), 8u);
  EXPECT_GE(task_names("goal").size(), 6u);
  EXPECT_EQ(resolve_tasks("all").size(), 14u);
  EXPECT_EQ(resolve_tasks("hammer"), std::vector<std::string>{"hammer"});
  auto list = resolve_tasks("hammer,goal,window-open,hammer");
  ASSERT_EQ(list.size(), 2u + task_names("goal").size());
  EXPECT_EQ(list.front(), "hammer");
  EXPECT_EQ(list[1], task_names("goal").front());
  EXPECT_EQ(list.back(), "window-open");
  EXPECT_EQ(resolve_tasks("mw8,all").size(), 14u);
  EXPECT_THROW(resolve_tasks("hammer,"), std::invalid_argument);
  EXPECT_THROW(resolve_tasks("hammer,,goal"), std::invalid_argument);
  EXPECT_THROW(resolve_tasks("hammer,hamer"), std::invalid_argument);
  try {
    resolve_tasks("hamer");
    FAIL();
  } catch (const std::invalid_argument& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("hammer"), std::string::npos);
    EXPECT_NE(m.find("mw8"), std::string::npos);
  }
  for (auto& t : all_task_names()) {
    auto task = make_task(t);
    EXPECT_GE(task->instructions().size(), 3u) << t;
    EXPECT_GT(task->horizon(), 0);
  }
}

TEST(Mujoco, ErrorHookThrowsInsteadOfExiting) {
  install_mujoco_hooks();
  EXPECT_THROW(mju_error("deliberate"), MujocoError);
  EXPECT_THROW(load_model("/nonexistent/scene.xml"), MujocoError);
}

TEST(Demos, RoundTripAndCorruption) {
  RunOptions opt;
  opt.record = true;
  opt.image_size = 16;
  std::vector<EpisodeSpec> specs(2);
  specs[0].task = "button-press";
  specs[1].task = "goal-press-blue";
  specs[1].seed = 4;
  auto res = run_episodes(specs, [] { return std::make_unique<ExpertController>(); }, opt);
  std::vector<DemoEpisode> eps = {res[0].trace, res[1].trace};
  std::string path = ::testing::TempDir() + "/demo_test.demo";
  write_demo_file(path, eps);
  auto back = read_demo_file(path);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].task, "goal-press-blue");
  EXPECT_EQ(back[1].instruction, "press the blue button");
  EXPECT_EQ(back[0].front, eps[0].front);
  EXPECT_EQ(back[0].action, eps[0].action);
  EXPECT_EQ(back[0].length(), res[0].length);
  EXPECT_TRUE(back[0].success);
  EXPECT_EQ(back[0].front.size(), static_cast<size_t>(back[0].length()) * 16 * 16 * 3);
  std::string data = read_file(path);
  write_file_atomic(path, data.substr(0, data.size() / 2));
  try {
    read_demo_file(path);
    FAIL() << "truncated file accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
  }
}

}  // namespace
}  // namespace sieve::sim
