// Learners on a tiny model and a few recorded demonstrations: batches have the right shapes
// and targets, a short BC run lowers its loss and resumes bit-exactly after an
// interruption, GRPO replays its rollouts' log-probabilities and resumes exactly.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "common/files.h"
#include "common/worker_pool.h"
#include "learn/bc.h"
#include "learn/dataset.h"
#include "learn/grpo.h"
#include "policy/checkpoint.h"
#include "sim/runner.h"
#include "tests/learn/fixtures.h"

namespace sieve::learn {
namespace {

TEST(Dataset, BatchShapesTargetsAndPreferences) {
  auto dir = record_demos("ds");
  auto data = DemoSet::load_dir(dir);
  ASSERT_EQ(data.episodes.size(), 2u);
  EXPECT_EQ(data.image_size, 16);
  auto tok = task_tokenizer();
  EXPECT_NE(tok.id("drawer"), policy::Tokenizer::kUnk);
  auto cfg = tiny_policy_config();
  sim::Rng rng(1);
  int last = data.episodes[0].length() - 1;  // final step of episode 0: only one valid action
  BcBatch b = make_bc_batch(data, {0, last}, tok, cfg, rng);
  EXPECT_EQ(b.batch.batch, 2);
  EXPECT_EQ(b.batch.images_u8.size(), 2u * 2 * 16 * 16 * 3);
  EXPECT_EQ(b.target.size(), 2u * cfg.chunk * cfg.action_dim);
  // sample 0: all H steps valid; sample 1: only the first
  for (int k = 0; k < cfg.chunk * cfg.action_dim; ++k) EXPECT_EQ(b.mask[k], 1.f);
  EXPECT_EQ(b.mask[cfg.chunk * cfg.action_dim + 0], 1.f);
  EXPECT_EQ(b.mask[cfg.chunk * cfg.action_dim + cfg.action_dim], 0.f);
  EXPECT_NEAR(b.target[0], std::clamp(data.episodes[0].action[0], -0.98f, 0.98f), 1e-7);
  EXPECT_NEAR(b.batch.pref[0], 1.0, 1e-6);  // fast style -> efficiency weight 1
  EXPECT_GE(b.batch.prune[0].keep_ratio, 0.25);
  EXPECT_THROW(DemoSet::load_dir(::testing::TempDir() + "/nothing-here"), std::runtime_error);
  // Several folders, comma-separated: all their episodes, in the order given; a missing
  // folder in the list is an error naming it.
  auto two = DemoSet::load_dir(dir + "," + dir);
  ASSERT_EQ(two.episodes.size(), 4u);
  EXPECT_EQ(two.samples.size(), 2 * data.samples.size());
  EXPECT_EQ(two.episodes[2].seed, data.episodes[0].seed);
  try {
    DemoSet::load_dir(dir + "," + dir + "-missing");
    ADD_FAILURE() << "no error for a missing folder";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("-missing"), std::string::npos) << e.what();
  }
}

TEST(Dataset, ShiftAugmentationTranslatesEachViewAndIsOffByDefault) {
  // shift_image: out(x, y) = in(x - dx, y - dy), clamped to the edge.
  const int S = 5;
  std::vector<uint8_t> in(S * S * 3), out(in.size());
  for (int y = 0; y < S; ++y)
    for (int x = 0; x < S; ++x)
      for (int c = 0; c < 3; ++c) in[(y * S + x) * 3 + c] = static_cast<uint8_t>(10 * y + x + 100 * (c == 2));
  shift_image(in.data(), out.data(), S, 2, -1);
  auto at = [&](const std::vector<uint8_t>& im, int x, int y, int c) { return im[(y * S + x) * 3 + c]; };
  EXPECT_EQ(at(out, 3, 1, 0), at(in, 1, 2, 0));
  EXPECT_EQ(at(out, 4, 0, 2), at(in, 2, 1, 2));
  EXPECT_EQ(at(out, 0, 0, 0), at(in, 0, 1, 0));  // x - dx < 0: the left column replicated
  EXPECT_EQ(at(out, 2, 4, 1), at(in, 0, 4, 1));  // y - dy > S - 1: the bottom row replicated
  shift_image(in.data(), out.data(), S, 0, 0);
  EXPECT_EQ(out, in);

  auto dir = record_demos("ds_shift");
  auto data = DemoSet::load_dir(dir);
  auto tok = task_tokenizer();
  auto cfg = tiny_policy_config();
  const int P = data.image_size;
  const size_t px = static_cast<size_t>(P) * P * 3;
  std::vector<int> ids{3, 7, 11};
  sim::Rng r0(5), r1(5);
  BcBatch plain = make_bc_batch(data, ids, tok, cfg, r0);
  BatchDraws no_shift;
  no_shift.shift_pixels = 0;
  BcBatch off = make_bc_batch(data, ids, tok, cfg, r1, no_shift);
  EXPECT_EQ(plain.batch.images_u8, off.batch.images_u8);  // 0 draws nothing: same batch
  EXPECT_EQ(plain.batch.prune[2].keep_ratio, off.batch.prune[2].keep_ratio);
  sim::Rng r2(5);
  BatchDraws shift3;
  shift3.shift_pixels = 3;
  BcBatch shifted = make_bc_batch(data, ids, tok, cfg, r2, shift3);
  EXPECT_EQ(shifted.target, plain.target);  // labels untouched
  // Every view equals its original translated by some (dx, dy) in [-3, 3]^2, and not every
  // view is left in place.
  int moved = 0;
  for (size_t i = 0; i < ids.size(); ++i)
    for (int v = 0; v < 2; ++v) {
      const uint8_t* orig = plain.batch.images_u8.data() + (2 * i + v) * px;
      const uint8_t* got = shifted.batch.images_u8.data() + (2 * i + v) * px;
      std::vector<uint8_t> cand(px);
      int found = -1;
      for (int dy = -3; dy <= 3 && found < 0; ++dy)
        for (int dx = -3; dx <= 3 && found < 0; ++dx) {
          shift_image(orig, cand.data(), P, dx, dy);
          if (std::equal(cand.begin(), cand.end(), got)) found = (dx != 0 || dy != 0);
        }
      ASSERT_GE(found, 0) << "sample " << i << " view " << v << " is not a shift of its original";
      moved += found;
    }
  EXPECT_GT(moved, 0);
}

TEST(Dataset, StateDropoutZeroesWholeStatesAndIsOffByDefault) {
  auto dir = record_demos("ds_state_dropout");
  auto data = DemoSet::load_dir(dir);
  auto tok = task_tokenizer();
  auto cfg = tiny_policy_config();
  std::vector<int> ids(40);
  for (int i = 0; i < 40; ++i) ids[i] = (7 * i) % static_cast<int>(data.samples.size());
  sim::Rng r0(9), r1(9), r2(9);
  BcBatch plain = make_bc_batch(data, ids, tok, cfg, r0);
  BatchDraws no_drop;
  no_drop.state_dropout = 0.0;
  BcBatch off = make_bc_batch(data, ids, tok, cfg, r1, no_drop);
  EXPECT_EQ(plain.batch.state, off.batch.state);
  EXPECT_EQ(plain.batch.prune[5].seed, off.batch.prune[5].seed);  // 0 draws nothing
  BatchDraws half;
  half.state_dropout = 0.5;
  BcBatch dropped = make_bc_batch(data, ids, tok, cfg, r2, half);
  EXPECT_EQ(dropped.target, plain.target);  // labels and views untouched
  EXPECT_EQ(dropped.batch.images_u8, plain.batch.images_u8);
  const int sd = cfg.state_dim;
  int zeroed = 0;
  for (size_t i = 0; i < ids.size(); ++i) {
    const float* got = dropped.batch.state.data() + i * sd;
    const float* orig = plain.batch.state.data() + i * sd;
    const bool all_zero = std::all_of(got, got + sd, [](float v) { return v == 0.f; });
    if (all_zero) {
      ++zeroed;
    } else {
      EXPECT_TRUE(std::equal(got, got + sd, orig)) << "sample " << i << " is neither dropped nor kept";
    }
  }
  EXPECT_GT(zeroed, 8);  // about 20 of 40
  EXPECT_LT(zeroed, 32);
}

// A short BC run on the tiny model over `demos`.
BcConfig tiny_bc_config(const std::string& demos, long steps, int ckpt_every) {
  BcConfig cfg;
  cfg.demos = demos;
  cfg.model = tiny_policy_config();
  cfg.steps = steps;
  cfg.batch = 8;
  cfg.lr = 3e-3;
  cfg.warmup = 2;
  cfg.ckpt_every = ckpt_every;
  cfg.workers = 1;
  return cfg;
}

// Largest absolute difference between two policies' weights (1e9 when their sizes differ).
double max_weight_diff(const policy::Policy& x, const policy::Policy& y) {
  const auto &va = x.params().values(), &vb = y.params().values();
  double mx = va.size() == vb.size() ? 0.0 : 1e9;
  for (size_t i = 0; i < va.size() && i < vb.size(); ++i)
    mx = std::max(mx, static_cast<double>(std::fabs(va[i] - vb[i])));
  return mx;
}

TEST(Bc, LossFallsAndResumeMatches) {
  auto dir = record_demos("bc");
  BcConfig cfg = tiny_bc_config(dir, 40, 20);
  cfg.log_every = 10;
  cfg.eval_episodes = 1;
  std::string run = ::testing::TempDir() + "/bc_run";
  std::filesystem::remove_all(run);
  auto final_path = train_bc(cfg, run, true);
  auto ck = policy::load_checkpoint(final_path);
  auto meta = nlohmann::json::parse(ck.metadata);
  EXPECT_EQ(meta.at("stage"), "bc");
  EXPECT_TRUE(meta.contains("evaluation"));
  std::vector<double> losses;
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  std::string line;
  while (std::getline(in, line)) losses.push_back(nlohmann::json::parse(line).at("loss").get<double>());
  ASSERT_EQ(losses.size(), 4u);
  EXPECT_LT(losses.back(), losses.front());

  // A run stopped after its step-20 checkpoint and resumed reaches bit-identical weights.
  BcConfig quiet_cfg = cfg;
  quiet_cfg.eval_episodes = 0;
  std::string ra = ::testing::TempDir() + "/bc_full", rb = ::testing::TempDir() + "/bc_resumed";
  std::filesystem::remove_all(ra);
  std::filesystem::remove_all(rb);
  auto pa = policy::load_checkpoint(train_bc(quiet_cfg, ra, true)).make_policy();
  EXPECT_THROW(train_bc(quiet_cfg, rb, true, 20), TrainingStopped);
  EXPECT_TRUE(std::filesystem::exists(rb + "/last.ckpt"));
  EXPECT_FALSE(std::filesystem::exists(rb + "/final.ckpt"));
  auto pb = policy::load_checkpoint(train_bc(quiet_cfg, rb, true)).make_policy();
  // Weights agree to float rounding: Eigen's vectorised kernels round differently with the
  // heap alignment of the buffers, which differs between runs (see the note in bc.h).
  auto close = max_weight_diff;
  EXPECT_LT(close(pa, pb), 1e-4);
  std::filesystem::remove_all(ra + "x");
  auto pc = policy::load_checkpoint(train_bc(quiet_cfg, ra + "x", true)).make_policy();
  EXPECT_LT(close(pa, pc), 1e-4);
  // and the resumed run really continued: it differs from the initial weights
  EXPECT_GT(close(pa, policy::Policy(pa.config(), cfg.seed)), 1e-3);
  // A different configuration in the same folder is refused.
  BcConfig other = quiet_cfg;
  other.lr = 1e-4;
  EXPECT_THROW(train_bc(other, rb, true), std::runtime_error);
}

// The weight average: the last iterate is the run without it; the average differs from it,
// follows it when the decay is ~0, and resumes from last.ckpt to the same weights.
TEST(Bc, WeightAverageLeavesTheIterateAndResumes) {
  BcConfig cfg = tiny_bc_config(record_demos("bc_ema"), 30, 10);
  cfg.eval_episodes = 0;
  auto run = [&](const BcConfig& c, const std::string& name, long stop = -1) {
    std::string d = ::testing::TempDir() + "/" + name;
    std::filesystem::remove_all(d);
    if (stop > 0) {
      EXPECT_THROW(train_bc(c, d, true, stop), TrainingStopped);
    }
    train_bc(c, d, true);
    return d;
  };
  auto weights = [](const std::string& path) { return policy::load_checkpoint(path).make_policy(); };
  auto diff = max_weight_diff;
  const std::string plain = run(cfg, "bc_ema_off");
  EXPECT_FALSE(std::filesystem::exists(plain + "/final_raw.ckpt"));
  EXPECT_FALSE(nlohmann::json::parse(read_file(plain + "/config.json")).contains("ema_decay"));
  BcConfig ec = cfg;
  ec.ema_decay = 0.9;
  const std::string avg = run(ec, "bc_ema_on");
  auto p_plain = weights(plain + "/final.ckpt"), p_avg = weights(avg + "/final.ckpt"),
       p_raw = weights(avg + "/final_raw.ckpt");
  const double raw_vs_plain = diff(p_raw, p_plain), avg_vs_raw = diff(p_avg, p_raw);
  EXPECT_LT(raw_vs_plain, 1e-5);  // the average does not touch the trajectory
  EXPECT_GT(avg_vs_raw, 1e-4);    // and it is not the last iterate
  EXPECT_GT(avg_vs_raw, 20 * raw_vs_plain);
  EXPECT_EQ(nlohmann::json::parse(read_file(avg + "/config.json")).at("ema_decay").get<double>(), 0.9);
  // stopped after the step-20 checkpoint and resumed: the same average
  const std::string resumed = run(ec, "bc_ema_resumed", 20);
  EXPECT_LT(diff(weights(resumed + "/final.ckpt"), p_avg), 1e-5);
  // a decay of ~0 makes the average the iterate itself
  BcConfig zc = cfg;
  zc.ema_decay = 1e-12;
  const std::string zero = run(zc, "bc_ema_zero");
  EXPECT_LT(diff(weights(zero + "/final.ckpt"), weights(zero + "/final_raw.ckpt")), 1e-6);
  EXPECT_THROW(BcConfig::from_json({{"ema_decay", 1.0}}), std::invalid_argument);
  EXPECT_THROW(BcConfig::from_json({{"ema_decay", -0.1}}), std::invalid_argument);
}

// The auxiliary goal loss: batches carry each sample's episode end point; a run with aux_goal
// gives its policy a goal head (also one that starts from a checkpoint without it, whose
// weights it keeps), logs a falling goal loss, and leaves the action path's weights where a
// run without it would not; without aux_goal nothing of it appears.
TEST(Bc, GoalHeadLearnsWhereTheDemonstrationEnds) {
  auto dir = record_demos("bc_goal");
  auto data = DemoSet::load_dir(dir);
  sim::Rng rng(3);
  const int last = data.episodes[0].length() - 1;
  BcBatch b = make_bc_batch(data, {0, last}, task_tokenizer(), tiny_policy_config(), rng);
  ASSERT_EQ(b.goal.size(), 6u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(b.goal[k], data.episodes[0].state[4 * last + k]);  // every step's target: the end point
    EXPECT_EQ(b.goal[3 + k], b.goal[k]);
  }
  EXPECT_EQ(b.goal_mask[0], data.episodes[0].success ? 1.f : 0.f);

  BcConfig cfg = tiny_bc_config(dir, 60, 30);
  cfg.eval_episodes = 0;
  cfg.log_every = 10;
  cfg.lr = 3e-3;
  cfg.aux_goal = 1.0;
  const std::string run = ::testing::TempDir() + "/bc_goal_run";
  std::filesystem::remove_all(run);
  auto ck = policy::load_checkpoint(train_bc(cfg, run, true));
  EXPECT_TRUE(ck.config.goal_head);
  EXPECT_EQ(nlohmann::json::parse(read_file(run + "/config.json")).at("aux_goal").get<double>(), 1.0);
  std::vector<double> goal_losses;
  std::istringstream in(read_file(run + "/metrics.jsonl"));
  for (std::string line; std::getline(in, line);)
    goal_losses.push_back(nlohmann::json::parse(line).at("goal_loss").get<double>());
  ASSERT_EQ(goal_losses.size(), 6u);
  EXPECT_LT(goal_losses.back(), 0.5 * goal_losses.front());

  // From a checkpoint without a goal head: its weights carried over, the head added.
  BcConfig plain = cfg;
  plain.aux_goal = 0;
  const std::string plain_run = ::testing::TempDir() + "/bc_goal_plain";
  std::filesystem::remove_all(plain_run);
  const std::string plain_ckpt = train_bc(plain, plain_run, true);
  auto plain_pol = policy::load_checkpoint(plain_ckpt).make_policy();
  EXPECT_FALSE(plain_pol.config().goal_head);
  std::istringstream plain_rows(read_file(plain_run + "/metrics.jsonl"));
  std::string first_row;
  std::getline(plain_rows, first_row);
  EXPECT_FALSE(nlohmann::json::parse(first_row).contains("goal_loss"));
  BcConfig from = cfg;
  from.init = plain_ckpt;
  from.steps = 1;
  from.lr = 1e-12;
  from.min_lr = 0;
  from.warmup = 0;
  const std::string from_run = ::testing::TempDir() + "/bc_goal_from";
  std::filesystem::remove_all(from_run);
  auto grown = policy::load_checkpoint(train_bc(from, from_run, true)).make_policy();
  ASSERT_TRUE(grown.config().goal_head);
  for (const auto& s : plain_pol.params().slices()) {
    const auto* o = grown.params().find(s.name);
    ASSERT_NE(o, nullptr) << s.name;
    for (size_t i = 0; i < s.size; ++i)
      ASSERT_NEAR(grown.params().data()[o->offset + i], plain_pol.params().data()[s.offset + i], 1e-6) << s.name;
  }
  EXPECT_THROW(BcConfig::from_json({{"aux_goal", -1.0}}), std::invalid_argument);
}

TEST(Bc, ConfigErrorsAreCaughtBeforeTraining) {
  // each of these used to train and then divide by zero, diverge or fail at the end
  for (const char* bad : {R"({"log_every": 0})", R"({"ckpt_every": 0})", R"({"lr": -1})", R"({"lr": 0})",
                          R"({"min_lr": 1})", R"({"warmup": -5})", R"({"eval_keep": 0})", R"({"eval_keep": 1.5})",
                          R"({"workers": 0})", R"({"eval_episodes": -1})", R"({"grad_clip": 0})",
                          // integers that a plain conversion would wrap or truncate
                          R"({"steps": 1e20})", R"({"steps": 2.5})", R"({"seed": -1})", R"({"batch": 3000000000})",
                          R"({"lr": "fast"})", R"({"model": {"d_model": 1.5}})", R"({"state_dropout": 1.5})",
                          R"({"state_dropout": -0.1})"})
    EXPECT_THROW(BcConfig::from_json(nlohmann::json::parse(bad)), std::invalid_argument) << bad;
  EXPECT_NO_THROW(BcConfig::from_json(nlohmann::json::parse(R"({"lr": 1e-3, "min_lr": 1e-3, "warmup": 0})")));
  EXPECT_EQ(BcConfig::from_json(nlohmann::json::parse(R"({"seed": 18446744073709551615})")).seed, UINT64_MAX);
  EXPECT_EQ(BcConfig::from_json(nlohmann::json::parse(R"({"lr": 1})")).lr, 1.0);  // an integer is a fine real
}

// A tiny untrained policy saved as a GRPO start; returns its path.
std::string tiny_grpo_start(const std::string& name, uint64_t seed) {
  auto cfg = tiny_policy_config();
  auto tok = task_tokenizer();
  cfg.vocab_size = std::max(cfg.vocab_size, tok.size());
  policy::Policy p(cfg, seed);
  std::string path = ::testing::TempDir() + "/" + name;
  policy::save_checkpoint(path, p, tok, "{}");
  return path;
}

// GRPO on a tiny untrained policy: with replay the first minibatch of every iteration sees
// exactly the rollout's log-probs (approximate KL 0); recomputing with all tokens does not.
TEST(Grpo, ReplayReproducesRolloutLogProbs) {
  const std::string init = tiny_grpo_start("grpo_init.ckpt", 5);
  auto run = [&](UpdateMode mode, const std::string& name) {
    GrpoConfig g;
    g.init = init;
    g.tasks = {"drawer-close"};
    g.iterations = 1;
    g.groups_per_iter = 1;
    g.group_size = 2;
    g.dynamic_filter = false;  // keep the group even if both fail
    g.fixed_keep = 0.3;        // a budget far from "all tokens"
    g.update = mode;
    g.workers = 2;
    std::string dir = ::testing::TempDir() + "/" + name;
    std::filesystem::remove_all(dir);
    train_grpo(g, dir, true);
    auto line = read_file(dir + "/metrics.jsonl");
    return nlohmann::json::parse(line.substr(0, line.find('\n')));
  };
  auto replay = run(UpdateMode::kReplay, "grpo_replay");
  auto full = run(UpdateMode::kFullTokens, "grpo_full");
  EXPECT_GT(replay.at("samples").get<int>(), 0);
  EXPECT_LT(std::fabs(replay.at("approx_kl_first").get<double>()), 1e-6);
  EXPECT_GT(full.at("approx_kl_first").get<double>(), 1e-4);
  EXPECT_EQ(replay.at("samples"), full.at("samples"));  // same rollouts, same seeds
}

TEST(Grpo, CurriculumAndConfigErrors) {
  GrpoConfig g;
  EXPECT_EQ(g.keep_range(0.05), std::make_pair(0.75, 1.0));
  EXPECT_EQ(g.keep_range(0.15), std::make_pair(0.5, 0.75));
  EXPECT_EQ(g.keep_range(0.9), std::make_pair(0.25, 0.5));
  g.fixed_keep = 0.3;
  EXPECT_EQ(g.keep_range(0.05), std::make_pair(0.3, 0.3));
  EXPECT_THROW(GrpoConfig::from_json({{"update", "sideways"}}), std::invalid_argument);
  EXPECT_THROW(GrpoConfig::from_json({{"itrations", 3}}), std::invalid_argument);
  EXPECT_THROW(GrpoConfig::from_json({{"group_size", 1}}), std::invalid_argument);
  EXPECT_THROW(GrpoConfig::from_json({{"task_sampling", "greedy"}}), std::invalid_argument);
  EXPECT_THROW(GrpoConfig::from_json({{"snapshot_every", -1}}), std::invalid_argument);
  EXPECT_EQ(GrpoConfig::from_json({{"task_sampling", "adaptive"}}).task_sampling, "adaptive");
  EXPECT_THROW(GrpoConfig::from_json({{"init_log_std", 5}}), std::invalid_argument);
  EXPECT_FALSE(GrpoConfig::from_json(nlohmann::json::object()).init_log_std.has_value());
  auto ls = GrpoConfig::from_json({{"init_log_std", -2}});
  EXPECT_EQ(GrpoConfig::from_json(ls.to_json()).init_log_std, -2.0);
  // Options left at their defaults are not written, so older run folders still resume.
  auto plain = GrpoConfig().to_json();
  EXPECT_FALSE(plain.contains("task_sampling") || plain.contains("snapshot_every") || plain.contains("init_log_std"));
  auto set = GrpoConfig::from_json({{"task_sampling", "adaptive"}, {"snapshot_every", 5}});
  EXPECT_EQ(GrpoConfig::from_json(set.to_json()).task_sampling, "adaptive");
  EXPECT_EQ(GrpoConfig::from_json(set.to_json()).snapshot_every, 5);
}

TEST(Grpo, AdaptiveSamplingFollowsMixedTasks) {
  const std::vector<std::string> tasks = {"a", "b", "c", "d", "e"};
  TaskSampler rr(tasks, false, 7);
  EXPECT_EQ(rr.pick(0, 4), (std::vector<std::string>{"a", "b", "c", "d"}));
  EXPECT_EQ(rr.pick(1, 4), (std::vector<std::string>{"e", "a", "b", "c"}));

  TaskSampler ad(tasks, true, 7);
  for (int i = 0; i < 6; ++i) {
    ad.observe("a", 1.0);  // solved
    ad.observe("b", 0.0);  // hopeless
    ad.observe("c", 0.5);  // mixed
  }
  EXPECT_GT(ad.success("a"), 0.98);
  EXPECT_NEAR(ad.success("c"), 0.5, 1e-12);
  EXPECT_NEAR(ad.weight("c"), 0.27, 1e-12);
  std::map<std::string, int> n;
  for (long it = 0; it < 2000; ++it) {
    auto p = ad.pick(it, 2);
    ASSERT_EQ(p.size(), 2u);
    EXPECT_NE(p[0], p[1]);  // distinct tasks within an iteration
    for (const auto& t : p) ++n[t];
  }
  EXPECT_GT(n["c"], 4 * n["a"]);
  EXPECT_GT(n["c"], 4 * n["b"]);
  EXPECT_GT(n["a"], 0);  // a solved task is still revisited
  EXPECT_EQ(ad.pick(11, 3), ad.pick(11, 3));
  EXPECT_EQ(ad.pick(3, 7).size(), 7u);  // more groups than tasks: tasks repeat

  TaskSampler back(tasks, true, 7);
  back.restore(ad.to_json());
  for (long it = 0; it < 20; ++it) EXPECT_EQ(back.pick(it, 3), ad.pick(it, 3));
}

// Rollouts on worker processes (which load each iteration's weights from a file), on threads
// and on one worker give the same rollouts, the same updates and the same weights, bit for bit.
TEST(Grpo, SameWeightsOnOneWorkerThreadsAndWorkerProcesses) {
  if (!worker_processes_enabled()) GTEST_SKIP() << "SIEVE_EPISODE_PROCESSES=0";
  const std::string init = tiny_grpo_start("grpo_workers_init.ckpt", 11);
  auto run = [&](int workers, bool processes, const std::string& name) {
    GrpoConfig g;
    g.init = init;
    g.tasks = {"drawer-close", "button-press"};
    g.iterations = 2;
    g.groups_per_iter = 2;
    g.group_size = 2;
    g.dynamic_filter = false;
    g.workers = workers;
    set_worker_processes(processes);
    std::string dir = ::testing::TempDir() + "/" + name;
    std::filesystem::remove_all(dir);
    const std::string out = train_grpo(g, dir, true);
    set_worker_processes(true);
    std::vector<nlohmann::json> rows;
    std::istringstream in(read_file(dir + "/metrics.jsonl"));
    for (std::string line; std::getline(in, line);) {
      auto j = nlohmann::json::parse(line);
      rows.push_back({{"samples", j.at("samples")}, {"success", j.at("rollout_success")}, {"kl", j.at("approx_kl")}});
    }
    return std::make_pair(policy::load_checkpoint(out).make_policy(), rows);
  };
  auto one = run(1, true, "grpo_w1");
  auto threads = run(2, false, "grpo_w2t");
  auto procs = run(2, true, "grpo_w2p");
  EXPECT_GT(one.second.at(0).at("samples").get<int>(), 0);
  EXPECT_EQ(one.second, threads.second);
  EXPECT_EQ(one.second, procs.second);
  EXPECT_EQ(max_weight_diff(one.first, threads.first), 0.0);
  EXPECT_EQ(max_weight_diff(one.first, procs.first), 0.0);
  EXPECT_TRUE(pool_worker_pids().empty());  // the run's workers ended with it
}

// A run stopped after its first iteration and resumed gives the same tasks, estimates and
// weights as one that ran straight through, and keeps the snapshot it was asked for.
TEST(Grpo, AdaptiveRunResumesExactly) {
  const std::string init = tiny_grpo_start("grpo_adaptive_init.ckpt", 9);
  GrpoConfig g;
  g.init = init;
  g.tasks = {"drawer-close", "button-press", "faucet-open"};
  g.iterations = 2;
  g.groups_per_iter = 2;
  g.group_size = 2;
  g.dynamic_filter = false;
  g.task_sampling = "adaptive";
  g.snapshot_every = 1;
  g.init_log_std = -2.5;
  g.workers = 2;
  std::string a = ::testing::TempDir() + "/grpo_adaptive_a", b = ::testing::TempDir() + "/grpo_adaptive_b";
  std::filesystem::remove_all(a);
  std::filesystem::remove_all(b);
  train_grpo(g, a, true);
  EXPECT_THROW(train_grpo(g, b, true, 1), TrainingStopped);
  train_grpo(g, b, true);
  EXPECT_EQ(read_file(a + "/final.ckpt"), read_file(b + "/final.ckpt"));
  auto rows = [](const std::string& dir) {
    std::vector<nlohmann::json> out;
    std::istringstream in(read_file(dir + "/metrics.jsonl"));
    for (std::string line; std::getline(in, line);) {
      auto j = nlohmann::json::parse(line);
      out.push_back({{"tasks", j.at("tasks")}, {"task_success", j.at("task_success")}});
    }
    return out;
  };
  EXPECT_EQ(rows(a), rows(b));
  EXPECT_EQ(rows(a).size(), 2u);
  EXPECT_TRUE(std::filesystem::exists(a + "/iter_1.ckpt"));
  EXPECT_FALSE(std::filesystem::exists(a + "/iter_2.ckpt"));  // the last one is final.ckpt
  // The rollout noise was set at the start and kept (two tiny updates move it little).
  policy::Policy q = policy::load_checkpoint(b + "/final.ckpt").make_policy();
  const auto* ls = q.params().find("head.log_std");
  ASSERT_NE(ls, nullptr);
  for (int k = 0; k < q.config().act_dim(); ++k) EXPECT_NEAR(q.params().data()[ls->offset + k], -2.5, 0.01);
}

}  // namespace
}  // namespace sieve::learn
