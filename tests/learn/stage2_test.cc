// Expert relabelling (DAgger rounds of stage I) and the multi-objective stage II on a tiny
// model: labels are the expert's actions along the visited states, rounds are saved and
// reused on resume, stage II trains the head only (the backbone stays bit-identical),
// resumes from its checkpoint with critics, and rejects bad configurations.
#include <gtest/gtest.h>

#include <filesystem>
#include <set>

#include "common/files.h"
#include "common/worker_pool.h"
#include "learn/bc.h"
#include "learn/config.h"
#include "learn/dagger.h"
#include "learn/dataset.h"
#include "learn/grpo.h"
#include "learn/linear_support.h"
#include "learn/morl.h"
#include "policy/checkpoint.h"
#include "sim/runner.h"
#include "tests/learn/fixtures.h"

namespace sieve::learn {
namespace {

TEST(Dagger, LabelsAreTheExpertsActionsAlongTheVisitedStates) {
  policy::Policy pol(tiny_policy_config(), 3);
  auto tok = task_tokenizer();
  DaggerRound r;
  r.tasks = {"drawer-close"};
  r.episodes_per_task = 2;
  r.workers = 2;
  // beta = 1: every step executes the expert, so the episode is the expert's own and the
  // labels must equal a plain expert run of the same spec.
  r.beta = 1.0;
  auto eps = collect_dagger(pol, tok, r);
  ASSERT_EQ(eps.size(), 2u);
  std::vector<sim::EpisodeSpec> specs;
  for (int i = 0; i < 2; ++i) {
    sim::EpisodeSpec s;
    s.task = "drawer-close";
    s.seed = r.seed + i;
    s.train_randomize = true;
    sim::Rng knob(s.seed * 7919 + 17);
    s.expert = sim::expert_style(sim::uniform(knob, 0.0, 1.0));
    specs.push_back(s);
  }
  sim::RunOptions opt;
  opt.record = true;
  opt.image_size = 16;
  auto ref = sim::run_episodes(specs, [] { return std::make_unique<sim::ExpertController>(); }, opt);
  for (int i = 0; i < 2; ++i) {
    EXPECT_TRUE(eps[i].success);
    ASSERT_EQ(eps[i].length(), ref[i].length);
    EXPECT_EQ(eps[i].action, ref[i].trace.action);
    EXPECT_EQ(eps[i].front, ref[i].trace.front);
    EXPECT_EQ(eps[i].seed, specs[i].seed);
  }
  // beta = 0: the untrained policy drives and fails; every visited step still has a label.
  r.beta = 0.0;
  r.episodes_per_task = 1;
  auto own = collect_dagger(pol, tok, r);
  ASSERT_EQ(own.size(), 1u);
  EXPECT_FALSE(own[0].success);
  EXPECT_EQ(own[0].action.size(), static_cast<size_t>(own[0].length()) * 4);
  EXPECT_NE(own[0].front, eps[0].front);  // a different trajectory from the expert's
  r.beta = 2.0;
  EXPECT_THROW(collect_dagger(pol, tok, r), std::invalid_argument);
}

TEST(Dagger, RoundsJoinTheDataAndAreReusedOnResume) {
  BcConfig cfg;
  cfg.demos = record_demos("dagger_demos");
  cfg.model = tiny_policy_config();
  cfg.steps = 10;
  cfg.batch = 4;
  cfg.warmup = 1;
  cfg.log_every = 5;
  cfg.ckpt_every = 5;
  cfg.eval_episodes = 0;
  cfg.workers = 2;
  cfg.dagger.rounds = 2;
  cfg.dagger.episodes_per_task = 1;
  cfg.dagger.steps_per_round = 10;
  std::string run = fresh_dir("dagger_run");
  // Stop inside round 1: rounds 0 and 1 are collected and saved.
  EXPECT_THROW(train_bc(cfg, run, true, 25), TrainingStopped);
  ASSERT_TRUE(std::filesystem::exists(run + "/dagger/round_0.demo"));
  ASSERT_TRUE(std::filesystem::exists(run + "/dagger/round_1.demo"));
  auto r1 = std::filesystem::last_write_time(run + "/dagger/round_1.demo");
  auto final_path = train_bc(cfg, run, true);
  EXPECT_EQ(std::filesystem::last_write_time(run + "/dagger/round_1.demo"), r1);  // reused, not recollected
  auto meta = nlohmann::json::parse(policy::load_checkpoint(final_path).metadata);
  EXPECT_GT(meta.at("dagger").at("steps").get<long>(), 0);
  EXPECT_EQ(meta.at("demonstrations").at("episodes").get<long>(), 2);
  // the log holds one line per collected round
  int rounds = 0;
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  for (std::string line; std::getline(in, line);) rounds += nlohmann::json::parse(line).contains("dagger_round");
  EXPECT_EQ(rounds, 2);
  // starting from a checkpoint with no demonstration steps is allowed
  BcConfig ft = cfg;
  ft.init = final_path;
  ft.steps = 0;
  ft.dagger.rounds = 1;
  EXPECT_NO_THROW(train_bc(ft, fresh_dir("dagger_ft"), true));
  ft.dagger.rounds = 0;
  nlohmann::json j = ft.to_json();
  EXPECT_THROW(BcConfig::from_json(j), std::invalid_argument);  // nothing to train
}

std::string tiny_checkpoint(const std::string& name) {
  std::string path = ::testing::TempDir() + "/" + name + ".ckpt";
  policy::Policy p(tiny_policy_config(), 5);
  policy::save_checkpoint(path, p, task_tokenizer(), "{}");
  return path;
}

MorlConfig tiny_morl(const std::string& init) {
  MorlConfig c;
  c.init = init;
  c.tasks = {"drawer-close"};
  c.iterations = 3;
  c.episodes_per_iter = 2;
  c.updates_per_iter = 20;
  c.batch = 16;
  c.warmup_updates = 10;
  c.warmup_actor_every = 5;
  c.eval_episodes = 0;
  c.workers = 2;
  return c;
}

double max_diff(const policy::Policy& a, const policy::Policy& b, bool head) {
  double mx = 0;
  const auto& pa = a.params();
  const auto& pb = b.params();
  for (size_t i = 0; i < pa.slices().size(); ++i) {
    const auto& s = pa.slice(i);
    if ((s.name.rfind(policy::Policy::kHeadPrefix, 0) == 0) != head) continue;
    if (s.name == "head.log_std") continue;  // set from the config at the start of stage II
    for (size_t k = 0; k < s.size; ++k)
      mx = std::max(mx, static_cast<double>(std::fabs(pa.data()[s.offset + k] - pb.data()[s.offset + k])));
  }
  return mx;
}

// Collection on worker processes, on threads and on one worker fills the replay buffer with
// the same items: the same head and critics, bit for bit.
TEST(Morl, SameHeadOnOneWorkerThreadsAndWorkerProcesses) {
  if (!worker_processes_enabled()) GTEST_SKIP() << "SIEVE_EPISODE_PROCESSES=0";
  auto init = tiny_checkpoint("morl_workers_init");
  auto run = [&](int workers, bool processes, const std::string& name) {
    MorlConfig cfg = tiny_morl(init);
    cfg.iterations = 2;
    cfg.workers = workers;
    set_worker_processes(processes);
    const std::string dir = fresh_dir(name);
    train_morl(cfg, dir, true);
    set_worker_processes(true);
    return policy::load_checkpoint(dir + "/last.ckpt");  // the head with its critics
  };
  auto one = run(1, true, "morl_w1"), threads = run(2, false, "morl_w2t"), procs = run(2, true, "morl_w2p");
  for (const auto* other : {&threads, &procs}) {
    EXPECT_EQ(max_diff(one.make_policy(), other->make_policy(), true), 0.0);
    for (const char* g : {"q1", "q2"}) {
      ASSERT_NE(one.group(g), nullptr);
      ASSERT_NE(other->group(g), nullptr);
      ASSERT_EQ(one.group(g)->tensors.size(), other->group(g)->tensors.size());
      for (size_t t = 0; t < one.group(g)->tensors.size(); ++t)
        EXPECT_EQ(one.group(g)->tensors[t].data, other->group(g)->tensors[t].data) << g;
    }
  }
  EXPECT_TRUE(pool_worker_pids().empty());
}

TEST(Morl, TrainsTheHeadOnlyAndResumes) {
  auto init = tiny_checkpoint("morl_init");
  auto prior = policy::load_checkpoint(init).make_policy();
  MorlConfig cfg = tiny_morl(init);
  std::string run = fresh_dir("morl_run");
  EXPECT_THROW(train_morl(cfg, run, true, 2), TrainingStopped);
  ASSERT_TRUE(std::filesystem::exists(run + "/last.ckpt"));
  auto last = policy::load_checkpoint(run + "/last.ckpt");
  for (const char* g : {"q1", "q2", "t1", "t2", "morl_state"}) EXPECT_NE(last.group(g), nullptr) << g;
  auto final_path = train_morl(cfg, run, true);
  auto pol = policy::load_checkpoint(final_path).make_policy();
  EXPECT_EQ(max_diff(pol, prior, false), 0.0);  // frozen backbone
  EXPECT_GT(max_diff(pol, prior, true), 1e-6);  // the head learned
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  int lines = 0;
  for (std::string line; std::getline(in, line); ++lines) {
    auto j = nlohmann::json::parse(line);
    EXPECT_TRUE(std::isfinite(j.at("critic_loss").get<double>()));
    EXPECT_GT(j.at("buffer").get<long>(), 0);
  }
  EXPECT_EQ(lines, 3);

  // The w/o-FiLM ablation: a concatenation head on the same frozen backbone.
  MorlConfig cat = cfg;
  cat.head = "concat";
  cat.iterations = 1;
  auto cp = policy::load_checkpoint(train_morl(cat, fresh_dir("morl_concat"), true)).make_policy();
  EXPECT_EQ(cp.config().head, policy::HeadKind::kConcat);
  int compared = 0;
  for (const auto& sl : cp.params().slices()) {
    if (sl.name.rfind(policy::Policy::kHeadPrefix, 0) == 0) continue;
    const auto* o = prior.params().find(sl.name);
    ASSERT_NE(o, nullptr) << sl.name;
    for (size_t k = 0; k < sl.size; ++k)
      ASSERT_EQ(cp.params().data()[sl.offset + k], prior.params().data()[o->offset + k]) << sl.name;
    ++compared;
  }
  EXPECT_GT(compared, 5);

  // A fresh FiLM head: same backbone, a head that is not stage I's (no updates, so it is the
  // fresh initialisation itself).
  MorlConfig fresh = cfg;
  fresh.fresh_head = true;
  fresh.iterations = 1;
  fresh.updates_per_iter = 0;
  auto fp = policy::load_checkpoint(train_morl(fresh, fresh_dir("morl_fresh_film"), true)).make_policy();
  EXPECT_EQ(fp.config().head, policy::HeadKind::kFilm);
  EXPECT_EQ(max_diff(fp, prior, false), 0.0);
  EXPECT_GT(max_diff(fp, prior, true), 1e-3);
  EXPECT_TRUE(MorlConfig::from_json(fresh.to_json()).fresh_head);
  EXPECT_FALSE(cfg.to_json().contains("fresh_head"));
}

// The residual actor: the stage-I head stays as it was, a zero-started branch learns on top of it,
// and the exported checkpoint carries the branch (eval and serve load it like any policy).
// Every remedy of the config runs: relabelling, Monte-Carlo calibration, clipped targets, the gate.
TEST(Morl, ResidualActorTrainsItsBranchOnlyWithEveryRemedy) {
  auto init = tiny_checkpoint("morl_res_init");
  auto prior = policy::load_checkpoint(init).make_policy();
  MorlConfig cfg = tiny_morl(init);
  cfg.actor = "residual";
  cfg.residual_hidden = 8;
  cfg.residual_scale = 0.3;
  cfg.relabel = 0.5;
  cfg.mc_updates = 25;  // the first iteration and a bit: the actor waits for them
  cfg.clip_targets = true;
  cfg.bootstrap_gate = true;
  cfg.warmup = false;
  cfg.lr_actor = 1e-2;
  const auto round = MorlConfig::from_json(cfg.to_json());
  EXPECT_EQ(round.actor, "residual");
  EXPECT_EQ(round.residual_hidden, 8);
  EXPECT_EQ(round.mc_updates, 25);
  EXPECT_TRUE(round.clip_targets && round.bootstrap_gate);
  EXPECT_DOUBLE_EQ(round.relabel, 0.5);
  EXPECT_FALSE(tiny_morl(init).to_json().contains("actor"));  // defaults stay out: older runs resume
  std::string run = fresh_dir("morl_residual");
  auto pol = policy::load_checkpoint(train_morl(cfg, run, true)).make_policy();
  ASSERT_EQ(pol.config().residual_hidden, 8);
  EXPECT_DOUBLE_EQ(pol.config().residual_scale, 0.3);
  double branch = 0;
  for (const auto& sl : pol.params().slices()) {
    if (sl.name.rfind(policy::Policy::kResidualPrefix, 0) == 0) {
      if (sl.name == "head.res1.w")
        for (size_t k = 0; k < sl.size; ++k) branch = std::max(branch, double(std::fabs(pol.params().data()[sl.offset + k])));
      continue;
    }
    if (sl.name == "head.log_std") continue;
    const auto* o = prior.params().find(sl.name);
    ASSERT_NE(o, nullptr) << sl.name;
    for (size_t k = 0; k < sl.size; ++k)
      ASSERT_EQ(pol.params().data()[sl.offset + k], prior.params().data()[o->offset + k]) << sl.name;
  }
  EXPECT_GT(branch, 0.0);  // the branch left its zero start
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  int lines = 0;
  for (std::string line; std::getline(in, line); ++lines) {
    auto j = nlohmann::json::parse(line);
    EXPECT_TRUE(std::isfinite(j.at("critic_loss").get<double>()));
    if (lines == 0) {
      EXPECT_EQ(j.at("actor_loss").get<double>(), 0.0);  // calibration: no actor step yet
    }
  }
  EXPECT_EQ(lines, 3);

  // The advantage-weighted actor moves the branch too, and leaves the stage-I head alone.
  MorlConfig awr = cfg;
  awr.actor_loss = "awr";
  awr.iterations = 2;
  EXPECT_EQ(MorlConfig::from_json(awr.to_json()).actor_loss, "awr");
  auto ap = policy::load_checkpoint(train_morl(awr, fresh_dir("morl_awr"), true)).make_policy();
  EXPECT_EQ(max_diff(ap, prior, false), 0.0);
  const auto* w1 = ap.params().find("head.res1.w");
  ASSERT_NE(w1, nullptr);
  double awr_branch = 0;
  for (size_t k = 0; k < w1->size; ++k) awr_branch = std::max(awr_branch, double(std::fabs(ap.params().data()[w1->offset + k])));
  EXPECT_GT(awr_branch, 0.0);

  MorlConfig bad = cfg;
  bad.fresh_head = true;
  EXPECT_THROW(MorlConfig::from_json(bad.to_json()), std::invalid_argument);
  nlohmann::json j = cfg.to_json();
  j["actor"] = "gated";
  EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument);
  j = cfg.to_json();
  j["relabel"] = 1.5;
  EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument);
}

// An ensemble of critics: every critic and its target is saved and restored, each starts from
// its own seed, every one learns, the actor moves, and a run folder of four does not resume as two.
TEST(Morl, CriticEnsembleSavesEveryCriticAndResumes) {
  auto init = tiny_checkpoint("morl_ens_init");
  MorlConfig cfg = tiny_morl(init);
  cfg.variant = "gpi";
  cfg.critics = 4;
  cfg.actor = "residual";
  cfg.residual_gain = true;
  cfg.residual_hidden = 8;
  cfg.actor_loss = "awr";
  cfg.warmup = false;
  cfg.lr_actor = 1e-2;
  EXPECT_EQ(MorlConfig::from_json(cfg.to_json()).critics, 4);
  EXPECT_FALSE(tiny_morl(init).to_json().contains("critics"));  // the twins' run folders resume as they were
  const std::string run = fresh_dir("morl_ens");
  EXPECT_THROW(train_morl(cfg, run, true, 1), TrainingStopped);
  const auto first = policy::load_checkpoint(run + "/last.ckpt");
  for (const char* g : {"q1", "q2", "q3", "q4", "t1", "t2", "t3", "t4"}) ASSERT_NE(first.group(g), nullptr) << g;
  EXPECT_EQ(first.group("q5"), nullptr);
  EXPECT_NE(first.group("q3")->tensors[0].data, first.group("q4")->tensors[0].data);  // own starts
  MorlConfig twins = cfg;
  twins.critics = 2;
  EXPECT_THROW(train_morl(twins, run, true), std::runtime_error);
  train_morl(cfg, run, true);  // resumes at iteration 1 and runs to the end
  const auto last = policy::load_checkpoint(run + "/last.ckpt");
  for (const char* g : {"q1", "q2", "q3", "q4", "t1", "t2", "t3", "t4"}) {
    ASSERT_NE(last.group(g), nullptr) << g;
    EXPECT_NE(last.group(g)->tensors[0].data, first.group(g)->tensors[0].data) << g;  // it learned after the resume
  }
  const auto pol = last.make_policy();
  const auto* w1 = pol.params().find("head.res1.w");
  ASSERT_NE(w1, nullptr);
  double branch = 0;
  for (size_t k = 0; k < w1->size; ++k) branch = std::max(branch, double(std::fabs(pol.params().data()[w1->offset + k])));
  EXPECT_GT(branch, 0.0);  // the gain left its zero start
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  int lines = 0;
  for (std::string line; std::getline(in, line); ++lines)
    EXPECT_TRUE(std::isfinite(nlohmann::json::parse(line).at("critic_loss").get<double>()));
  EXPECT_EQ(lines, 3);
  nlohmann::json j = cfg.to_json();
  j["critics"] = 1;
  EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument);
}

// The episodic gain search at toy size: two antithetic pairs per iteration, a fast rate.
MorlConfig tiny_gain_search(const std::string& init) {
  MorlConfig cfg = tiny_morl(init);
  cfg.actor = "residual";
  cfg.residual_gain = true;
  cfg.residual_hidden = 8;
  cfg.actor_loss = "es";
  cfg.es_success = 10.0;
  cfg.episodes_per_iter = 4;
  cfg.lr_actor = 0.05;
  return cfg;
}

// One number from every row of a run's metrics.jsonl, in order.
std::vector<double> metrics_column(const std::string& run, const std::string& key) {
  std::vector<double> v;
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  for (std::string line; std::getline(in, line);) v.push_back(nlohmann::json::parse(line).at(key).get<double>());
  return v;
}

// The episodic gain search: no critic trains and the replay buffer stays empty, only the gain
// branch moves (the same shift for every chunk step), each iteration logs the spread of its
// pairs' return differences and the gain, and a stopped run resumes to the same end.
TEST(Morl, EpisodicGainSearchMovesTheGainOnlyAndResumes) {
  auto init = tiny_checkpoint("morl_es_init");
  auto prior = policy::load_checkpoint(init).make_policy();
  MorlConfig cfg = tiny_gain_search(init);
  cfg.es_sigma = 0.5;
  cfg.es_axes = 3;  // the gripper's gain stays 1
  EXPECT_DOUBLE_EQ(MorlConfig::from_json(cfg.to_json()).es_sigma, 0.5);
  EXPECT_DOUBLE_EQ(MorlConfig::from_json(cfg.to_json()).es_success, 10.0);
  const std::string run = fresh_dir("morl_es");
  EXPECT_THROW(train_morl(cfg, run, true, 2), TrainingStopped);
  const auto stopped = policy::load_checkpoint(run + "/last.ckpt");
  const auto pol = policy::load_checkpoint(train_morl(cfg, run, true)).make_policy();
  const std::string whole = fresh_dir("morl_es_whole");
  const auto straight = policy::load_checkpoint(train_morl(cfg, whole, true)).make_policy();
  EXPECT_EQ(max_diff(pol, straight, true), 0.0);  // the resumed run ends where the straight one does
  EXPECT_EQ(max_diff(pol, prior, false), 0.0);
  const int A = pol.config().action_dim, HA = pol.config().act_dim();
  double moved = 0;
  for (const auto& sl : pol.params().slices()) {
    const auto* o = prior.params().find(sl.name);
    if (sl.name.rfind(policy::Policy::kResidualPrefix, 0) == 0) {
      if (sl.name == "head.res1.b") {
        for (int k = 0; k < HA; ++k) {
          moved = std::max(moved, double(std::fabs(pol.params().data()[sl.offset + k])));
          EXPECT_EQ(pol.params().data()[sl.offset + k], pol.params().data()[sl.offset + k % A]);  // one gain per axis
          if (k % A == 3) {
            EXPECT_EQ(pol.params().data()[sl.offset + k], 0.f);  // the gripper's, never shifted
          }
        }
      }
      continue;
    }
    if (sl.name == "head.log_std") continue;
    ASSERT_NE(o, nullptr) << sl.name;
    for (size_t k = 0; k < sl.size; ++k)
      ASSERT_EQ(pol.params().data()[sl.offset + k], prior.params().data()[o->offset + k]) << sl.name;
  }
  EXPECT_GT(moved, 0.0);
  const auto last = policy::load_checkpoint(run + "/last.ckpt");
  const auto* q1 = last.group("q1");
  ASSERT_NE(q1, nullptr);
  EXPECT_EQ(q1->tensors[0].data, stopped.group("q1")->tensors[0].data);  // the critics did not train
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  int lines = 0;
  for (std::string line; std::getline(in, line); ++lines) {
    auto j = nlohmann::json::parse(line);
    EXPECT_EQ(j.at("buffer").get<long>(), 0);
    EXPECT_EQ(j.at("updates").get<long>(), 0);
    EXPECT_GT(j.at("es_spread").get<double>(), 0.0);
    const double sp = j.at("es_success_pairs").get<double>();
    EXPECT_TRUE(sp == 0.0 || sp == 0.5 || sp == 1.0) << sp;  // two pairs per iteration
    ASSERT_EQ(j.at("gain_w0_half_w1").size(), 3u);
    EXPECT_EQ(j.at("gain_w0_half_w1")[0].size(), static_cast<size_t>(A));
  }
  EXPECT_EQ(lines, 3);
  for (auto [key, value] : std::vector<std::pair<std::string, nlohmann::json>>{
           {"episodes_per_iter", 3}, {"residual_gain", false}, {"es_sigma", 0.0}, {"es_success", -1.0}, {"es_axes", 0}, {"es_relabel", 0},
           {"es_relabel", 65}, {"es_relabel_radius", -0.1}, {"es_relabel_radius", 1.5}, {"actor", "head"}}) {
    nlohmann::json bad = cfg.to_json();
    bad[key] = value;
    EXPECT_THROW(MorlConfig::from_json(bad), std::invalid_argument) << key;
  }
  // The gain that also reads the raw preference: its checkpoint says so, res0 is pref_dim wider,
  // and the search still moves the branch alone.
  cfg.residual_raw_w = true;
  EXPECT_TRUE(MorlConfig::from_json(cfg.to_json()).residual_raw_w);
  EXPECT_FALSE(MorlConfig::from_json(tiny_morl(init).to_json()).residual_raw_w);
  const auto raw = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_es_raw_w"), true)).make_policy();
  EXPECT_TRUE(raw.config().residual_raw_w);
  EXPECT_EQ(raw.params().find("head.res0.w")->size,
            static_cast<size_t>(pol.params().find("head.res0.w")->size / pol.config().pref_embed *
                                (pol.config().pref_embed + pol.config().pref_dim)));
  EXPECT_EQ(max_diff(raw, prior, false), 0.0);
  // Each pair scored at four preferences: the same episodes (the first iteration's are those of
  // the run above), another step, and still the branch alone. A single-objective run scores at
  // its own weight only, so there the key changes nothing.
  MorlConfig rl = cfg;
  rl.es_relabel = 4;
  EXPECT_EQ(MorlConfig::from_json(rl.to_json()).es_relabel, 4);
  EXPECT_FALSE(cfg.to_json().contains("es_relabel"));
  const auto relabelled = policy::load_checkpoint(train_morl(rl, fresh_dir("morl_es_relabel"), true)).make_policy();
  EXPECT_GT(max_diff(relabelled, raw, true), 0.0);
  EXPECT_EQ(max_diff(relabelled, prior, false), 0.0);
  // Within a radius of each pair's own preference: other rows, so another step, the branch alone.
  MorlConfig near = rl;
  near.es_relabel_radius = 0.1;
  EXPECT_EQ(MorlConfig::from_json(near.to_json()).es_relabel_radius, 0.1);
  EXPECT_FALSE(rl.to_json().contains("es_relabel_radius"));
  const auto local = policy::load_checkpoint(train_morl(near, fresh_dir("morl_es_relabel_near"), true)).make_policy();
  EXPECT_GT(max_diff(local, relabelled, true), 0.0);
  EXPECT_EQ(max_diff(local, prior, false), 0.0);
  MorlConfig eff = cfg;
  eff.weights = "efficiency";
  MorlConfig eff_rl = eff;
  eff_rl.es_relabel = 4;
  const auto e1 = policy::load_checkpoint(train_morl(eff, fresh_dir("morl_es_eff"), true)).make_policy();
  const auto e4 = policy::load_checkpoint(train_morl(eff_rl, fresh_dir("morl_es_eff_relabel"), true)).make_policy();
  EXPECT_EQ(max_diff(e1, e4, true), 0.0);
  EXPECT_GT(max_diff(e1, raw, true), 0.0);
}

// lr_actor_end: the actor's rate falls on a cosine to it at the last iteration, so with an end of
// 0 the third of three iterations leaves the branch where the second put it; the rate each
// iteration ran at is in the metrics, and a constant rate (the default) keeps moving.
TEST(Morl, ActorRateFallsOnACosineToItsEnd) {
  MorlConfig cfg = tiny_gain_search(tiny_checkpoint("morl_lr_init"));
  ASSERT_EQ(cfg.iterations, 3);
  EXPECT_FALSE(cfg.to_json().contains("lr_actor_end"));
  MorlConfig cos = cfg;
  cos.lr_actor_end = 0.0;
  EXPECT_EQ(MorlConfig::from_json(cos.to_json()).lr_actor_end, 0.0);
  const std::string run = fresh_dir("morl_lr_cosine");
  EXPECT_THROW(train_morl(cos, run, true, 2), TrainingStopped);
  const auto second = policy::load_checkpoint(run + "/last.ckpt").make_policy();
  const auto third = policy::load_checkpoint(train_morl(cos, run, true)).make_policy();
  EXPECT_EQ(max_diff(third, second, true), 0.0);
  const std::vector<double> rates = metrics_column(run, "lr_actor");
  ASSERT_EQ(rates.size(), 3u);
  EXPECT_DOUBLE_EQ(rates[0], 0.05);
  EXPECT_NEAR(rates[1], 0.025, 1e-12);
  EXPECT_EQ(rates[2], 0.0);
  const std::string flat = fresh_dir("morl_lr_flat");
  EXPECT_THROW(train_morl(cfg, flat, true, 2), TrainingStopped);
  const auto flat_second = policy::load_checkpoint(flat + "/last.ckpt").make_policy();
  EXPECT_GT(max_diff(flat_second, second, true), 0.0);  // the second iteration ran at 0.05, not 0.025
  EXPECT_GT(max_diff(policy::load_checkpoint(train_morl(cfg, flat, true)).make_policy(), flat_second, true), 0.0);
  for (double bad : {-0.5, 0.06}) {
    nlohmann::json j = cfg.to_json();
    j["lr_actor_end"] = bad;
    EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument) << bad;
  }
}

// es_relabel_radius_end: the radius falls on a cosine to it, logged per iteration. The first
// iteration runs at the full radius, so it leaves the branch where a constant radius does; later
// rows lie nearer their pairs' preferences, so the branch then moves elsewhere.
TEST(Morl, RelabelRadiusFallsOnACosineToItsEnd) {
  MorlConfig cfg = tiny_gain_search(tiny_checkpoint("morl_radius_init"));
  ASSERT_EQ(cfg.iterations, 3);
  cfg.es_relabel = 4;
  cfg.es_relabel_radius = 0.5;
  EXPECT_FALSE(cfg.to_json().contains("es_relabel_radius_end"));
  MorlConfig cos = cfg;
  cos.es_relabel_radius_end = 0.02;
  EXPECT_EQ(MorlConfig::from_json(cos.to_json()).es_relabel_radius_end, 0.02);
  const std::string run = fresh_dir("morl_radius_cosine"), flat = fresh_dir("morl_radius_flat");
  EXPECT_THROW(train_morl(cos, run, true, 1), TrainingStopped);
  EXPECT_THROW(train_morl(cfg, flat, true, 1), TrainingStopped);
  EXPECT_EQ(max_diff(policy::load_checkpoint(run + "/last.ckpt").make_policy(),
                     policy::load_checkpoint(flat + "/last.ckpt").make_policy(), true), 0.0);
  const auto shrunk = policy::load_checkpoint(train_morl(cos, run, true)).make_policy();
  const auto wide = policy::load_checkpoint(train_morl(cfg, flat, true)).make_policy();
  EXPECT_GT(max_diff(shrunk, wide, true), 0.0);
  const std::vector<double> radii = metrics_column(run, "es_relabel_radius");
  ASSERT_EQ(radii.size(), 3u);
  EXPECT_DOUBLE_EQ(radii[0], 0.5);
  EXPECT_NEAR(radii[1], 0.26, 1e-12);
  EXPECT_NEAR(radii[2], 0.02, 1e-12);
  for (double bad : {0.0, 0.6, -0.5}) {
    nlohmann::json j = cos.to_json();
    j["es_relabel_radius_end"] = bad;
    EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument) << bad;
  }
  nlohmann::json spread = cos.to_json();  // no radius: the rows spread round [0, 1), nothing to shrink
  spread.erase("es_relabel_radius");
  EXPECT_THROW(MorlConfig::from_json(spread), std::invalid_argument);
}

// Per-preference scales: with one bin (or none) every row is divided by the rms over all rows;
// with bins, a quiet careful bin is divided by its own small rms, not by the loud fast bin's, so
// its rows weigh as much; a bin whose rows all scored alike gets 0. A run with bins moves the
// gain elsewhere than one without; one bin reruns to the same bytes as none; bad counts and
// non-es configs are refused.
TEST(Morl, PerPreferenceScalesGiveEveryPartOfThePreferencesTheSameSay) {
  const std::vector<float> w = {0.05f, 0.1f, 0.9f, 0.95f, 0.5f};
  const std::vector<double> d = {0.1, -0.1, 4.0, -2.0, 0.0};
  const double all = std::sqrt((0.01 + 0.01 + 16.0 + 4.0) / 5);
  for (int bins : {0, 1})
    for (double s : es_row_scales(w, d, bins)) EXPECT_NEAR(s, all, 1e-12) << bins;
  const std::vector<double> two = es_row_scales(w, d, 2);
  EXPECT_NEAR(two[0], 0.1, 1e-12);
  EXPECT_NEAR(two[1], 0.1, 1e-12);
  const double fast = std::sqrt((16.0 + 4.0 + 0.0) / 3);  // 0.5 falls in the upper bin
  for (int i : {2, 3, 4}) EXPECT_NEAR(two[i], fast, 1e-12) << i;
  const std::vector<double> five = es_row_scales(w, d, 5);
  EXPECT_EQ(five[4], 0.0);  // alone in its bin and scored alike: no step from it
  EXPECT_NEAR(five[2], std::sqrt(10.0), 1e-12);
  EXPECT_THROW(es_row_scales(w, {1.0}, 2), std::invalid_argument);

  MorlConfig cfg = tiny_gain_search(tiny_checkpoint("morl_bins_init"));
  cfg.es_relabel = 4;
  EXPECT_FALSE(cfg.to_json().contains("es_norm_bins"));
  MorlConfig binned = cfg, one = cfg;
  binned.es_norm_bins = 4;
  one.es_norm_bins = 1;
  EXPECT_EQ(MorlConfig::from_json(binned.to_json()).es_norm_bins, 4);
  const auto flat = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_bins_none"), true)).make_policy();
  const auto by_bin = policy::load_checkpoint(train_morl(binned, fresh_dir("morl_bins_four"), true)).make_policy();
  const auto by_one = policy::load_checkpoint(train_morl(one, fresh_dir("morl_bins_one"), true)).make_policy();
  EXPECT_GT(max_diff(by_bin, flat, true), 0.0);
  EXPECT_EQ(max_diff(by_one, flat, true), 0.0);
  for (int bad : {-1, 65}) {
    nlohmann::json j = cfg.to_json();
    j["es_norm_bins"] = bad;
    EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument) << bad;
  }
  nlohmann::json q = tiny_morl(tiny_checkpoint("morl_bins_init")).to_json();
  q["es_norm_bins"] = 4;
  EXPECT_THROW(MorlConfig::from_json(q), std::invalid_argument);
}

// Pairs dealt by each task's spread (Neyman's allocation): every task keeps one pair and the
// rest follow the spread, an unseen task counts as the widest; a run starts even, logs each
// iteration's deal, keeps the running spreads in last.ckpt so that a stopped run resumes to the
// straight run's end, and the key is refused without the shuffled deal or with too few pairs.
TEST(Morl, PairsFollowEachTasksSpreadAndTheRunResumesToTheSameEnd) {
  EXPECT_EQ(es_task_pairs({1.0, 3.0, 0.0, 1.0}, 10), (std::vector<int>{2, 3, 3, 2}));
  EXPECT_EQ(es_task_pairs({0.0, 0.0}, 4), (std::vector<int>{2, 2}));
  EXPECT_EQ(es_task_pairs({1.0, 9.0}, 12), (std::vector<int>{2, 10}));
  EXPECT_EQ(es_task_pairs({5.0, 0.001}, 2), (std::vector<int>{1, 1}));
  EXPECT_THROW(es_task_pairs({1.0, 1.0, 1.0}, 2), std::invalid_argument);
  EXPECT_THROW(es_task_pairs({}, 2), std::invalid_argument);

  MorlConfig cfg = tiny_gain_search(tiny_checkpoint("morl_alloc_init"));
  cfg.tasks = {"drawer-close", "button-press"};
  cfg.episodes_per_iter = 10;  // five pairs over two tasks
  cfg.iterations = 4;
  cfg.es_shuffle = true;
  EXPECT_FALSE(cfg.to_json().contains("es_pairs_by_spread"));
  cfg.es_pairs_by_spread = true;
  EXPECT_TRUE(MorlConfig::from_json(cfg.to_json()).es_pairs_by_spread);
  const std::string run = fresh_dir("morl_alloc");
  EXPECT_THROW(train_morl(cfg, run, true, 2), TrainingStopped);
  const auto stopped = policy::load_checkpoint(run + "/last.ckpt");
  const auto* ms = stopped.group("morl_state");
  ASSERT_NE(ms, nullptr);
  bool has = false;
  for (const auto& t : ms->tensors)
    if (t.name == "task_ms") {
      has = true;
      ASSERT_EQ(t.data.size(), 6u);  // per task a double as three floats
      EXPECT_GT(t.data[0], 0.f);  // both tasks were seen in two iterations
      EXPECT_GT(t.data[3], 0.f);
    }
  EXPECT_TRUE(has);
  const auto pol = policy::load_checkpoint(train_morl(cfg, run, true)).make_policy();
  const std::string whole = fresh_dir("morl_alloc_whole");
  const auto straight = policy::load_checkpoint(train_morl(cfg, whole, true)).make_policy();
  EXPECT_EQ(max_diff(pol, straight, true), 0.0);
  std::istringstream in(read_file(whole + "/metrics.jsonl"));
  int rows = 0;
  for (std::string line; std::getline(in, line); ++rows) {
    const auto n = nlohmann::json::parse(line).at("es_task_pairs").get<std::vector<int>>();
    ASSERT_EQ(n.size(), 2u);
    EXPECT_EQ(n[0] + n[1], 5);
    EXPECT_GE(std::min(n[0], n[1]), 1);
    if (rows == 0) {
      EXPECT_EQ(std::max(n[0], n[1]), 3);  // unseen alike: as even as five pairs allow
    }
  }
  EXPECT_EQ(rows, 4);
  nlohmann::json j = cfg.to_json();
  j["es_shuffle"] = false;
  EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument);
  nlohmann::json q = tiny_morl(tiny_checkpoint("morl_alloc_init")).to_json();
  q["es_pairs_by_spread"] = true;
  EXPECT_THROW(MorlConfig::from_json(q), std::invalid_argument);
  MorlConfig few = cfg;
  few.episodes_per_iter = 2;  // one pair for two tasks
  EXPECT_THROW(train_morl(few, fresh_dir("morl_alloc_few"), true), std::invalid_argument);
}

// The episodic gain search on two tasks, one antithetic pair each, reading the raw preference:
// the start of the task-aware tests below, which each add how the gain reads the task.
MorlConfig two_task_gain(const std::string& init) {
  MorlConfig cfg = tiny_gain_search(init);
  cfg.tasks = {"drawer-close", "button-press"};  // one pair per task
  cfg.residual_raw_w = true;
  cfg.es_sigma = 0.5;
  cfg.es_axes = 3;
  return cfg;
}

// The gain of a policy trained by two_task_gain on zero features: the two tasks' instructions,
// each at w_eff = 0 and 1 (rows 0-1: drawer-close, 2-3: button-press), and pre(row, a), the
// branch's pre-tanh output there.
struct TwoTaskGains {
  std::vector<std::vector<float>> bag;  // per task
  std::vector<float> z, w = {0.f, 1.f, 1.f, 0.f, 0.f, 1.f, 1.f, 0.f};
  policy::HeadCache<float> hc;
  int A = 0;
  TwoTaskGains(const policy::Policy& pol, const policy::Tokenizer& tok) : A(pol.config().act_dim()) {
    const auto& pc = pol.config();
    std::vector<float> bags;
    for (const char* task : {"drawer-close", "button-press"}) {
      sim::Env env(task, sim::EnvConfig{});
      bag.push_back(policy::instruction_bag(tok.encode(env.instruction(), pc.max_instr_len), pc));
      for (int i = 0; i < 2; ++i) bags.insert(bags.end(), bag.back().begin(), bag.back().end());
    }
    z.assign(4 * static_cast<size_t>(pc.z_dim()), 0.f);
    pol.head_forward(z.data(), w.data(), 4, hc, bags.data());
  }
  double pre(int row, int a) const { return std::atanh(double(hc.ro[static_cast<size_t>(row) * A + a])); }
};

// The largest |value| of a parameter slice (0 if the policy has none of that name).
double largest_weight(const policy::Policy& pol, const char* name) {
  const auto* sl = pol.params().find(name);
  double m = 0;
  for (size_t k = 0; sl && k < sl->size; ++k) m = std::max(m, double(std::fabs(pol.params().data()[sl->offset + k])));
  return m;
}

// The gain that also reads the instruction: on two tasks the search moves the branch alone, the
// checkpoint says so, res0 is vocab_size wider, the resumed run ends where the straight one does,
// and the two instructions get different gains at the same preference. Without an instruction
// the head refuses to run; critic-trained actors cannot have one, nor any other way of reading the task.
TEST(Morl, TaskAwareGainDiffersByInstruction) {
  auto init = tiny_checkpoint("morl_es_task_init");
  const auto ck = policy::load_checkpoint(init);
  const auto prior = ck.make_policy();
  MorlConfig cfg = two_task_gain(init);
  cfg.residual_task = true;
  EXPECT_TRUE(MorlConfig::from_json(cfg.to_json()).residual_task);
  EXPECT_FALSE(MorlConfig::from_json(tiny_morl(init).to_json()).residual_task);
  const std::string run = fresh_dir("morl_es_task");
  EXPECT_THROW(train_morl(cfg, run, true, 2), TrainingStopped);
  const auto pol = policy::load_checkpoint(train_morl(cfg, run, true)).make_policy();
  const auto straight = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_es_task_whole"), true)).make_policy();
  EXPECT_EQ(max_diff(pol, straight, true), 0.0);
  EXPECT_EQ(max_diff(pol, prior, false), 0.0);
  const auto& pc = pol.config();
  ASSERT_TRUE(pc.residual_task);
  EXPECT_EQ(pol.params().find("head.res0.w")->size,
            static_cast<size_t>(cfg.residual_hidden * (pc.pref_embed + pc.pref_dim + pc.vocab_size)));
  for (const auto& sl : pol.params().slices()) {
    if (sl.name.rfind(policy::Policy::kResidualPrefix, 0) == 0 || sl.name == "head.log_std") continue;
    const auto* o = prior.params().find(sl.name);
    ASSERT_NE(o, nullptr) << sl.name;
    for (size_t k = 0; k < sl.size; ++k)
      ASSERT_EQ(pol.params().data()[sl.offset + k], prior.params().data()[o->offset + k]) << sl.name;
  }
  std::vector<float> bags;
  for (const char* task : {"drawer-close", "button-press"}) {
    sim::Env env(task, sim::EnvConfig{});
    const auto bag = policy::instruction_bag(ck.tokenizer.encode(env.instruction(), pc.max_instr_len), pc);
    bags.insert(bags.end(), bag.begin(), bag.end());
  }
  const std::vector<float> z(2 * static_cast<size_t>(pc.z_dim()), 0.f), w = {0.5f, 0.5f, 0.5f, 0.5f};
  policy::HeadCache<float> hc;
  pol.head_forward(z.data(), w.data(), 2, hc, bags.data());
  double apart = 0;
  for (int a = 0; a < 3; ++a) apart = std::max(apart, double(std::fabs(hc.ro[a] - hc.ro[pc.act_dim() + a])));
  EXPECT_GT(apart, 0.0);
  EXPECT_THROW(pol.head_forward(z.data(), w.data(), 2, hc), std::invalid_argument);
  EXPECT_THROW(prior.head_forward(z.data(), w.data(), 2, hc, bags.data()), std::invalid_argument);
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  for (std::string line; std::getline(in, line);) EXPECT_EQ(nlohmann::json::parse(line).at("gain_w0_half_w1").size(), 3u);
  for (const char* reads : {"residual_task", "residual_task_offset", "residual_task_slope"}) {
    nlohmann::json bad = two_task_gain(init).to_json();
    bad[reads] = true;
    EXPECT_NO_THROW(MorlConfig::from_json(bad)) << reads;
    bad["actor_loss"] = "q";  // a critic-trained actor: the replay buffer keeps no instructions
    EXPECT_THROW(MorlConfig::from_json(bad), std::invalid_argument) << reads;
  }
}

// The gain with a task offset: the branch's hidden layer reads [e, w] alone (res0 no wider than
// without the task) and a separate map of the instruction's bag moves the pre-tanh output by a
// constant per instruction. After training on two tasks that map has moved, the two
// instructions' gains differ, and they differ by the same pre-tanh amount at every preference.
TEST(Morl, TaskOffsetShiftsTheGainByTheSameAmountAtEveryPreference) {
  auto init = tiny_checkpoint("morl_es_offset_init");
  const auto ck = policy::load_checkpoint(init);
  const auto prior = ck.make_policy();
  MorlConfig cfg = two_task_gain(init);
  cfg.residual_task_offset = true;
  const MorlConfig back = MorlConfig::from_json(cfg.to_json());
  EXPECT_TRUE(back.residual_task_offset);
  EXPECT_FALSE(back.residual_task);
  EXPECT_FALSE(MorlConfig::from_json(tiny_morl(init).to_json()).residual_task_offset);
  const auto pol = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_es_offset"), true)).make_policy();
  EXPECT_EQ(max_diff(pol, prior, false), 0.0);
  const auto& pc = pol.config();
  ASSERT_TRUE(pc.residual_task_offset);
  ASSERT_FALSE(pc.residual_task);
  EXPECT_EQ(pol.params().find("head.res0.w")->size,
            static_cast<size_t>(cfg.residual_hidden * (pc.pref_embed + pc.pref_dim)));
  const auto* off = pol.params().find("head.res_task.w");
  ASSERT_NE(off, nullptr);
  ASSERT_EQ(off->size, static_cast<size_t>(pc.act_dim() * pc.vocab_size));
  EXPECT_EQ(pol.params().find("head.res_task.b"), nullptr);
  EXPECT_EQ(prior.params().find("head.res_task.w"), nullptr);
  EXPECT_GT(largest_weight(pol, "head.res_task.w"), 0.0);
  const TwoTaskGains g(pol, ck.tokenizer);
  const int A = pc.act_dim();
  auto pre = [&](int row, int a) { return g.pre(row, a); };
  double apart = 0, between_w = 0;
  for (int a = 0; a < A; ++a) {
    apart = std::max(apart, std::fabs(pre(0, a) - pre(2, a)));
    between_w = std::max(between_w, std::fabs(pre(0, a) - pre(1, a)));
    EXPECT_NEAR(pre(0, a) - pre(2, a), pre(1, a) - pre(3, a), 1e-4) << a;  // the offset ignores w
  }
  EXPECT_GT(apart, 1e-3);
  EXPECT_GT(between_w, 1e-3);  // and the preference still moves the gain
  policy::HeadCache<float> hc;
  EXPECT_THROW(pol.head_forward(g.z.data(), g.w.data(), 4, hc), std::invalid_argument);
}

// The per-task slope scales the preference's share of the gain: the slope map moves in training,
// and each instruction's change of the pre-tanh output from w_eff = 0 to 1 is the shared change
// of res1's weighted sum times 1 + its own slope, so the two instructions' changes, each divided
// by 1 + its slope, agree.
TEST(Morl, TaskSlopeScalesThePreferencesShareOfTheGainPerInstruction) {
  auto init = tiny_checkpoint("morl_es_slope_init");
  const auto ck = policy::load_checkpoint(init);
  MorlConfig cfg = two_task_gain(init);
  cfg.residual_task_offset = cfg.residual_task_slope = true;
  EXPECT_TRUE(MorlConfig::from_json(cfg.to_json()).residual_task_slope);
  const auto pol = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_es_slope"), true)).make_policy();
  const auto& pc = pol.config();
  ASSERT_TRUE(pc.residual_task_slope);
  const auto* sl = pol.params().find("head.res_slope.w");
  ASSERT_NE(sl, nullptr);
  const float* W = pol.params().data() + sl->offset;  // (act_dim, vocab_size)
  EXPECT_GT(largest_weight(pol, "head.res_slope.w"), 0.0);
  const TwoTaskGains g(pol, ck.tokenizer);
  const int A = pc.act_dim();
  auto pre = [&](int row, int a) { return g.pre(row, a); };
  auto slope = [&](int t, int a) {
    double s = 0;
    for (int v = 0; v < pc.vocab_size; ++v) s += double(W[static_cast<size_t>(a) * pc.vocab_size + v]) * g.bag[t][v];
    return 1.0 + s;
  };
  double slopes_apart = 0;
  for (int a = 0; a < A; ++a) {
    slopes_apart = std::max(slopes_apart, std::fabs(slope(0, a) - slope(1, a)));
    EXPECT_NEAR((pre(1, a) - pre(0, a)) / slope(0, a), (pre(3, a) - pre(2, a)) / slope(1, a), 1e-3) << a;
  }
  EXPECT_GT(slopes_apart, 1e-4);
}

// The linear gain has no hidden layer: res1 reads the raw preference, so with the task offset
// and slope each instruction's pre-tanh gain is a line in w_eff. After training on two tasks the
// search has moved it, the two lines differ in offset and in slope (the slope map adds to the
// shared slope, so it moves from the first step), and the gain at w_eff = 0.25 lies a quarter of
// the way along each. Critic-trained actors, a bag read as an input and an additive branch are
// refused.
TEST(Morl, LinearGainIsALineInThePreferencePerInstruction) {
  auto init = tiny_checkpoint("morl_es_linear_init");
  const auto ck = policy::load_checkpoint(init);
  MorlConfig cfg = two_task_gain(init);
  cfg.residual_task_offset = cfg.residual_task_slope = cfg.residual_linear = true;
  EXPECT_TRUE(MorlConfig::from_json(cfg.to_json()).residual_linear);
  EXPECT_FALSE(MorlConfig::from_json(two_task_gain(init).to_json()).residual_linear);
  const auto pol = policy::load_checkpoint(train_morl(cfg, fresh_dir("morl_es_linear"), true)).make_policy();
  const auto& pc = pol.config();
  ASSERT_TRUE(pc.residual_linear);
  EXPECT_EQ(pol.params().find("head.res0.w"), nullptr);
  ASSERT_NE(pol.params().find("head.res1.w"), nullptr);
  EXPECT_EQ(pol.params().find("head.res1.w")->size, static_cast<size_t>(pc.act_dim() * pc.pref_dim));
  EXPECT_GT(largest_weight(pol, "head.res1.w"), 0.0);
  EXPECT_GT(largest_weight(pol, "head.res_task.w"), 0.0);
  const TwoTaskGains g(pol, ck.tokenizer);
  const int A = pc.act_dim();
  std::vector<float> bags, w;
  for (int t = 0; t < 2; ++t) {
    bags.insert(bags.end(), g.bag[t].begin(), g.bag[t].end());
    w.insert(w.end(), {0.25f, 0.75f});
  }
  policy::HeadCache<float> hc;
  pol.head_forward(g.z.data(), w.data(), 2, hc, bags.data());
  double apart = 0, moved = 0, slopes_apart = 0;
  for (int a = 0; a < A; ++a) {
    for (int t = 0; t < 2; ++t) {
      const double at0 = g.pre(2 * t, a), at1 = g.pre(2 * t + 1, a);
      EXPECT_NEAR(std::atanh(double(hc.ro[static_cast<size_t>(t) * A + a])), 0.75 * at0 + 0.25 * at1, 1e-4) << t << " " << a;
      moved = std::max(moved, std::fabs(at1 - at0));
    }
    apart = std::max(apart, std::fabs(g.pre(0, a) - g.pre(2, a)));
    slopes_apart = std::max(slopes_apart, std::fabs((g.pre(1, a) - g.pre(0, a)) - (g.pre(3, a) - g.pre(2, a))));
  }
  EXPECT_GT(moved, 1e-3);
  EXPECT_GT(apart, 1e-3);
  EXPECT_GT(slopes_apart, 1e-3);
  nlohmann::json bad = cfg.to_json();
  bad["actor_loss"] = "q";
  EXPECT_THROW(MorlConfig::from_json(bad), std::invalid_argument);
  bad = cfg.to_json();
  bad["residual_task"] = true;
  EXPECT_THROW(MorlConfig::from_json(bad), std::invalid_argument);
  policy::PolicyConfig additive = pc;
  additive.residual_gain = false;
  EXPECT_THROW(additive.validate(), std::invalid_argument);
}

// The preferences a pair is scored at: round the whole of [0, 1) by default; within the radius,
// alternately above and below and reflected at the ends, otherwise.
// Pair p runs on task p mod tasks. Without the shuffle it always runs in stratum p, so with 28
// pairs and 14 tasks task 1 meets only strata 1 and 15; shuffled, each iteration deals every
// stratum once and task 1 meets all 28 over the 160 iterations of a long run.
TEST(Morl, ShuffledStrataGiveEveryTaskEveryPreference) {
  const int P = 28, T = 14;
  std::set<int> fixed, dealt;
  int moved = 0;
  for (long it = 0; it < 160; ++it) {
    std::vector<int> seen(P, 0);
    const std::vector<int> old_deal = es_strata(7, it, P, false), deal = es_strata(7, it, P, true);
    ASSERT_EQ(old_deal.size(), static_cast<size_t>(P));
    ASSERT_EQ(deal.size(), static_cast<size_t>(P));
    for (int p = 0; p < P; ++p) {
      EXPECT_EQ(old_deal[p], p);
      const int s = deal[p];
      ASSERT_GE(s, 0);
      ASSERT_LT(s, P);
      ++seen[s];
      moved += s != p;
      if (p % T == 1) {
        fixed.insert(old_deal[p]);
        dealt.insert(s);
      }
    }
    EXPECT_EQ(seen, std::vector<int>(P, 1)) << it;
  }
  EXPECT_EQ(fixed, (std::set<int>{1, 15}));
  EXPECT_EQ(dealt.size(), static_cast<size_t>(P));
  EXPECT_GT(moved, 160 * P / 2);
  const std::vector<int> d7 = es_strata(7, 3, P, true), d8 = es_strata(8, 3, P, true);
  EXPECT_NE(d7[0] * 100 + d7[1], d8[0] * 100 + d8[1]);  // the deal follows the seed
  MorlConfig cfg;
  EXPECT_FALSE(cfg.to_json().contains("es_shuffle"));
  nlohmann::json j = cfg.to_json();
  j["es_shuffle"] = true;
  EXPECT_THROW(MorlConfig::from_json(j), std::invalid_argument);  // the default actor_loss q has no pairs
  j["actor"] = "residual";
  j["residual_gain"] = true;
  j["actor_loss"] = "es";
  j["episodes_per_iter"] = 28;
  EXPECT_TRUE(MorlConfig::from_json(j).es_shuffle);
  EXPECT_TRUE(MorlConfig::from_json(MorlConfig::from_json(j).to_json()).es_shuffle);
}

TEST(Morl, EsRelabelWeightsSpreadRoundOrNearThePairsOwn) {
  EXPECT_FLOAT_EQ(es_relabel_weight(0.3f, 0, 4, 0.0), 0.3f);
  EXPECT_NEAR(es_relabel_weight(0.3f, 1, 4, 0.0), 0.55f, 1e-6);
  EXPECT_NEAR(es_relabel_weight(0.3f, 3, 4, 0.0), 0.05f, 1e-6);  // 1.05 wraps round
  std::vector<float> got;
  for (int m = 0; m < 5; ++m) got.push_back(es_relabel_weight(0.5f, m, 5, 0.2));
  const std::vector<float> want = {0.5f, 0.6f, 0.4f, 0.7f, 0.3f};
  for (int m = 0; m < 5; ++m) EXPECT_NEAR(got[m], want[m], 1e-6) << m;
  EXPECT_NEAR(es_relabel_weight(0.05f, 4, 5, 0.2), 0.15f, 1e-6);  // 0.05 - 0.2 reflects at 0
  EXPECT_NEAR(es_relabel_weight(0.9f, 3, 5, 0.2), 0.9f, 1e-6);    // 0.9 + 0.2 reflects at 1
  for (int m = 0; m < 9; ++m)
    for (float w : {0.0f, 0.01f, 0.5f, 0.99f, 1.0f}) {
      const float we = es_relabel_weight(w, m, 9, 1.0);
      EXPECT_GE(we, 0.0f);
      EXPECT_LE(we, 1.0f);
    }
}

// The gpi variant trains on the weights of the linear-support outer loop: the extrema first,
// then the CCS's support and corners; the CCS is saved with last.ckpt and restored on resume.
TEST(Morl, GpiDrawsPreferencesFromLinearSupportAndResumesIt) {
  auto init = tiny_checkpoint("morl_gpi_init");
  MorlConfig cfg = tiny_morl(init);
  cfg.variant = "gpi";
  cfg.episodes_per_iter = 4;
  std::string run = fresh_dir("morl_gpi");
  EXPECT_THROW(train_morl(cfg, run, true, 2), TrainingStopped);
  auto saved = nlohmann::json::parse(read_file(run + "/linear_support.json"));
  EXPECT_EQ(saved.at("iteration").get<long>(), 2);
  auto ls = LinearSupport::from_json(saved);
  EXPECT_GE(ls.ccs().size(), 1u);
  EXPECT_GE(ls.visited().size(), 2u);  // both extrema were run in the first iteration
  EXPECT_EQ(ls.visited()[0][0] + ls.visited()[1][0], 1.0);  // (0, 1) and (1, 0), in some order
  for (const auto& w : ls.visited()) EXPECT_NEAR(w[0] + w[1], 1.0, 1e-6);
  train_morl(cfg, run, true);
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  std::vector<nlohmann::json> rows;
  for (std::string line; std::getline(in, line);) rows.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].at("train_weights").get<int>(), 2);  // (1, 0) and (0, 1)
  for (const auto& r : rows) {
    EXPECT_GE(r.at("ccs_size").get<int>(), 1);
    EXPECT_GE(r.at("train_weights").get<int>(), 2);  // the extrema never leave M
  }
  // capql keeps uniform preferences: no outer loop, nothing saved.
  MorlConfig cq = tiny_morl(init);
  cq.iterations = 1;
  std::string run2 = fresh_dir("morl_capql_uniform");
  train_morl(cq, run2, true);
  EXPECT_FALSE(std::filesystem::exists(run2 + "/linear_support.json"));
  EXPECT_EQ(nlohmann::json::parse(read_file(run2 + "/metrics.jsonl")).at("train_weights").get<int>(), 0);
}

// The single-objective baselines train every episode at one extreme weight, and their
// end-of-run evaluation runs at that weight alone.
TEST(Morl, SingleObjectiveBaselinesTrainAndEvaluateAtOneWeight) {
  auto init = tiny_checkpoint("morl_single_init");
  for (auto [mode, w_eff] : std::vector<std::pair<std::string, double>>{{"efficiency", 1.0}, {"safety", 0.0}}) {
    MorlConfig cfg = tiny_morl(init);
    cfg.weights = mode;
    cfg.iterations = 1;
    cfg.eval_episodes = 1;
    std::string run = fresh_dir("morl_single_" + mode);
    train_morl(cfg, run, true);
    EXPECT_FALSE(std::filesystem::exists(run + "/linear_support.json")) << mode;
    auto ev = nlohmann::json::parse(read_file(run + "/eval.json"));
    ASSERT_FALSE(ev.at("cells").empty()) << mode;
    for (const auto& c : ev.at("cells")) {
      const auto& w = c.at("preference").at("weights");
      ASSERT_EQ(w.size(), 2u) << mode;
      EXPECT_DOUBLE_EQ(w[0].get<double>(), w_eff) << mode;
      EXPECT_DOUBLE_EQ(w[1].get<double>(), 1.0 - w_eff) << mode;
    }
  }
}

// Every committed config reads: the shipped ones and the measured stage-II and setting-A ones.
// Every committed config reads and names its stage: the recipe's and the two stage-II settings'
// at the top of configs/ are self-contained (a "base" at most one file deep), the experiments in
// configs/experiments/ likewise.
TEST(Configs, EveryCommittedConfigReads) {
  int n = 0;
  for (const auto& f : std::filesystem::recursive_directory_iterator(std::string(SIEVE_SOURCE_DIR) + "/configs")) {
    if (f.path().extension() != ".json") continue;
    const auto raw = nlohmann::json::parse(read_file(f.path().string()));
    if (raw.contains("base")) {
      const auto base = f.path().parent_path() / raw.at("base").get<std::string>();
      EXPECT_FALSE(nlohmann::json::parse(read_file(base.string())).contains("base")) << f.path() << ": a chain of bases";
    }
    const auto j = read_config_file(f.path().string());
    const std::string stage = j.value("stage", "");
    if (stage == "bc") EXPECT_NO_THROW(BcConfig::from_json(j)) << f.path();
    else if (stage == "grpo") EXPECT_NO_THROW(GrpoConfig::from_json(j)) << f.path();
    else if (stage == "morl") EXPECT_NO_THROW(MorlConfig::from_json(j)) << f.path();
    else ADD_FAILURE() << f.path() << ": no stage";
    ++n;
  }
  EXPECT_GE(n, 40);
  const auto gain = MorlConfig::from_json(nlohmann::json::parse(read_file(std::string(SIEVE_SOURCE_DIR) + "/configs/morl_gain.json")));
  EXPECT_TRUE(gain.residual_gain);
  EXPECT_EQ(gain.actor, "residual");
  EXPECT_EQ(BcConfig::from_json(nlohmann::json::parse(read_file(std::string(SIEVE_SOURCE_DIR) + "/configs/bc_blind.json"))).preference,
            "random");
}

// A config names a base and states only what it changes; bases chain, relative to each file.
TEST(Configs, BaseChainsResolveRelativeToEachFile) {
  const std::string src = std::string(SIEVE_SOURCE_DIR) + "/configs/experiments/";
  const auto ens = MorlConfig::from_json(read_config_file(src + "morl_gain_ensemble.json"));
  EXPECT_EQ(ens.critics, 5);               // what the ensemble run changed
  EXPECT_DOUBLE_EQ(ens.gamma, 0.995);      // as morl_gain_on_shipped.json
  EXPECT_EQ(ens.iterations, 160);
  EXPECT_TRUE(ens.residual_gain);          // as morl_gain.json
  EXPECT_EQ(ens.init, "models/stage1.ckpt");
  const std::string d = fresh_dir("config_bases");
  std::filesystem::create_directories(d + "/sub");
  write_file_atomic(d + "/sub/a.json", R"({"stage": "morl", "gamma": 0.9, "seed": 3})");
  write_file_atomic(d + "/b.json", R"({"base": "sub/a.json", "seed": 4})");
  const auto b = read_config_file(d + "/b.json");
  EXPECT_EQ(b.at("seed").get<int>(), 4);
  EXPECT_DOUBLE_EQ(b.at("gamma").get<double>(), 0.9);
  EXPECT_FALSE(b.contains("base"));
  write_file_atomic(d + "/loop.json", R"({"base": "loop.json"})");
  write_file_atomic(d + "/ring1.json", R"({"base": "sub/../ring2.json"})");  // a cycle through two files, one named twice
  write_file_atomic(d + "/ring2.json", R"({"base": "ring1.json"})");
  write_file_atomic(d + "/num.json", R"({"base": 7})");
  write_file_atomic(d + "/bad.json", R"({"base": "sub/a.json",)");
  for (const char* f : {"loop.json", "ring1.json", "num.json", "bad.json"})
    EXPECT_THROW(read_config_file(d + "/" + f), std::invalid_argument) << f;
  // research configs stack one change on another: a chain of 40 bases resolves, the nearest key wins
  for (int i = 1; i <= 40; ++i)
    write_file_atomic(d + "/c" + std::to_string(i) + ".json",
                      R"({"base": ")" + (i == 1 ? std::string("sub/a.json") : "c" + std::to_string(i - 1) + ".json") +
                          R"(", "seed": )" + std::to_string(i) + "}");
  const auto deep = read_config_file(d + "/c40.json");
  EXPECT_EQ(deep.at("seed").get<int>(), 40);
  EXPECT_DOUBLE_EQ(deep.at("gamma").get<double>(), 0.9);
  write_file_atomic(d + "/gone.json", R"({"base": "no-such.json"})");
  EXPECT_THROW(read_config_file(d + "/gone.json"), std::runtime_error);
}

TEST(Morl, ConfigErrors) {
  nlohmann::json j = tiny_morl("x.ckpt").to_json();
  EXPECT_NO_THROW(MorlConfig::from_json(j));
  for (auto [key, value] : std::vector<std::pair<std::string, nlohmann::json>>{
           {"variant", "sac"}, {"head", "mlp"}, {"gamma", 1.0}, {"batch", 0}, {"tasks", {"no-such-task"}},
           {"keep_ratio", 0.0}, {"buffer", 4}, {"weights", "cone"}, {"unknown_key", 1}}) {
    nlohmann::json bad = j;
    bad[key] = value;
    EXPECT_THROW(MorlConfig::from_json(bad), std::invalid_argument) << key;
  }
  MorlConfig none = tiny_morl("");
  EXPECT_THROW(train_morl(none, fresh_dir("morl_none"), true), std::invalid_argument);
}

}  // namespace
}  // namespace sieve::learn
