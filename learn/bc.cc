// Stage I: behaviour cloning across keep ratios, with resume, averaging and validation. See bc.h.
#include "learn/bc.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>

#include "common/binio.h"
#include "common/files.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "eval/eval.h"
#include "learn/config.h"
#include "learn/dagger.h"
#include "learn/data_parallel.h"
#include "learn/dataset.h"
#include "learn/run_state.h"
#include "policy/checkpoint.h"
#include "policy/optim.h"

namespace sieve::learn {

BcConfig BcConfig::from_json(const nlohmann::json& j) {
  check_keys(j, {"stage", "demos", "init", "dagger", "model", "steps", "batch", "lr", "min_lr", "warmup", "weight_decay",
                 "grad_clip", "keep_lo", "keep_hi", "noise_sigma", "shift_pixels", "ema_decay", "preference", "aux_goal", "state_dropout", "batch_parts", "log_every", "ckpt_every",
                 "eval_episodes", "eval_keep", "workers", "seed"},
             "bc config");
  BcConfig c;
  try {
    read_key(j, "demos", c.demos);
    read_key(j, "init", c.init);
    if (j.contains("dagger")) {
      const auto& d = j.at("dagger");
      check_keys(d, {"rounds", "episodes_per_task", "steps_per_round", "beta", "seed"}, "bc config dagger");
      read_key(d, "rounds", c.dagger.rounds);
      read_key(d, "episodes_per_task", c.dagger.episodes_per_task);
      read_key(d, "steps_per_round", c.dagger.steps_per_round);
      read_key(d, "beta", c.dagger.beta);
      read_key(d, "seed", c.dagger.seed);
    }
    if (j.contains("model")) c.model = policy_config_from_json(j.at("model"));
    read_key(j, "steps", c.steps);
    read_key(j, "batch", c.batch);
    read_key(j, "lr", c.lr);
    read_key(j, "min_lr", c.min_lr);
    read_key(j, "warmup", c.warmup);
    read_key(j, "weight_decay", c.weight_decay);
    read_key(j, "grad_clip", c.grad_clip);
    read_key(j, "keep_lo", c.keep_lo);
    read_key(j, "keep_hi", c.keep_hi);
    read_key(j, "noise_sigma", c.noise_sigma);
    read_key(j, "shift_pixels", c.shift_pixels);
    read_key(j, "ema_decay", c.ema_decay);
    read_key(j, "preference", c.preference);
    read_key(j, "aux_goal", c.aux_goal);
    read_key(j, "state_dropout", c.state_dropout);
    read_key(j, "batch_parts", c.batch_parts);
    read_key(j, "log_every", c.log_every);
    read_key(j, "ckpt_every", c.ckpt_every);
    read_key(j, "eval_episodes", c.eval_episodes);
    read_key(j, "eval_keep", c.eval_keep);
    read_key(j, "workers", c.workers);
    read_key(j, "seed", c.seed);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("bc config: ") + e.what());
  }
  if (c.steps < 0 || c.batch < 1) throw std::invalid_argument("bc config: need steps >= 0 and batch >= 1");
  if (c.dagger.rounds < 0 || c.dagger.episodes_per_task < 1 || c.dagger.steps_per_round < 1)
    throw std::invalid_argument("bc config: dagger needs rounds >= 0, episodes_per_task >= 1, steps_per_round >= 1");
  if (!(c.dagger.beta >= 0 && c.dagger.beta <= 1)) throw std::invalid_argument("bc config: dagger beta must lie in [0, 1]");
  if (c.total_steps() < 1) throw std::invalid_argument("bc config: no steps to train (steps and dagger rounds are 0)");
  if (!(c.keep_lo > 0 && c.keep_lo <= c.keep_hi && c.keep_hi <= 1))
    throw std::invalid_argument("bc config: need 0 < keep_lo <= keep_hi <= 1");
  if (c.shift_pixels < 0 || c.shift_pixels > 16) throw std::invalid_argument("bc config: shift_pixels must be in 0..16");
  if (!(c.ema_decay >= 0 && c.ema_decay < 1)) throw std::invalid_argument("bc config: ema_decay must lie in [0, 1)");
  if (!(c.aux_goal >= 0 && c.aux_goal <= 100)) throw std::invalid_argument("bc config: aux_goal must lie in [0, 100]");
  if (!(c.state_dropout >= 0 && c.state_dropout <= 1))
    throw std::invalid_argument("bc config: state_dropout must lie in [0, 1]");
  if (c.preference != "demo" && c.preference != "random")
    throw std::invalid_argument("bc config: preference must be demo or random");
  if (c.batch_parts < 1 || c.batch_parts > c.batch)
    throw std::invalid_argument("bc config: batch_parts must lie in 1..batch (" + std::to_string(c.batch) + ")");
  if (!(c.lr > 0 && c.min_lr >= 0 && c.min_lr <= c.lr))
    throw std::invalid_argument("bc config: need lr > 0 and 0 <= min_lr <= lr");
  if (c.warmup < 0) throw std::invalid_argument("bc config: warmup must be >= 0");
  if (!(c.weight_decay >= 0) || !(c.grad_clip > 0) || !(c.noise_sigma >= 0))
    throw std::invalid_argument("bc config: need weight_decay >= 0, grad_clip > 0 and noise_sigma >= 0");
  if (c.log_every < 1 || c.ckpt_every < 1) throw std::invalid_argument("bc config: log_every and ckpt_every must be >= 1");
  if (c.eval_episodes < 0) throw std::invalid_argument("bc config: eval_episodes must be >= 0");
  if (!(c.eval_keep > 0 && c.eval_keep <= 1)) throw std::invalid_argument("bc config: eval_keep must lie in (0, 1]");
  if (c.workers < 1) throw std::invalid_argument("bc config: workers must be >= 1");
  return c;
}

nlohmann::json BcConfig::to_json() const {
  nlohmann::json j = {{"stage", "bc"},         {"demos", demos},
          {"init", init},
          {"dagger", {{"rounds", dagger.rounds}, {"episodes_per_task", dagger.episodes_per_task},
                      {"steps_per_round", dagger.steps_per_round}, {"beta", dagger.beta}, {"seed", dagger.seed}}},
          {"model", policy_config_to_json(model)},
          {"steps", steps},        {"batch", batch},
          {"lr", lr},              {"min_lr", min_lr},
          {"warmup", warmup},      {"weight_decay", weight_decay},
          {"grad_clip", grad_clip}, {"keep_lo", keep_lo},
          {"keep_hi", keep_hi},    {"noise_sigma", noise_sigma},
          {"log_every", log_every}, {"ckpt_every", ckpt_every},
          {"eval_episodes", eval_episodes}, {"eval_keep", eval_keep},
          {"workers", workers},    {"seed", seed}};
  if (shift_pixels > 0) j["shift_pixels"] = shift_pixels;  // absent when off: older run folders resume
  if (ema_decay > 0) j["ema_decay"] = ema_decay;
  if (preference != "demo") j["preference"] = preference;
  if (aux_goal > 0) j["aux_goal"] = aux_goal;
  if (state_dropout > 0) j["state_dropout"] = state_dropout;
  if (batch_parts != 2) j["batch_parts"] = batch_parts;  // absent at the default: older run folders resume
  return j;
}

namespace {

// The policy BC starts from: cfg.init's checkpoint (its config and tokenizer replace cfg.model
// and tok), or a fresh policy of cfg.model sized to the demonstrations and the vocabulary.
std::unique_ptr<policy::Policy> start_policy(BcConfig& cfg, const DemoSet& data, policy::Tokenizer& tok) {
  std::unique_ptr<policy::Policy> pol_ptr;
  if (!cfg.init.empty()) {
    auto ck = policy::load_checkpoint(cfg.init);
    pol_ptr = std::make_unique<policy::Policy>(ck.make_policy());
    tok = ck.tokenizer;
    if (cfg.aux_goal > 0 && !pol_ptr->config().goal_head) {  // every weight kept; the goal head starts fresh
      policy::PolicyConfig pc = pol_ptr->config();
      pc.goal_head = true;
      auto with = std::make_unique<policy::Policy>(pc, cfg.seed);
      with->params().copy_named_from(
          pol_ptr->params(), [](const std::string&) { return false; },
          [](const std::string& n) { return n.rfind(policy::Policy::kGoalPrefix, 0) == 0; }, "bc: " + cfg.init);
      pol_ptr = std::move(with);
    }
    cfg.model = pol_ptr->config();
    if (cfg.model.image_size != data.image_size)
      throw std::runtime_error("bc: '" + cfg.init + "' takes images of " + std::to_string(cfg.model.image_size) +
                               ", the demonstrations have " + std::to_string(data.image_size));
  } else {
    cfg.model.image_size = data.image_size;
    cfg.model.vocab_size = std::max(cfg.model.vocab_size, tok.size());
    if (cfg.aux_goal > 0) cfg.model.goal_head = true;
    cfg.model.validate();
    pol_ptr = std::make_unique<policy::Policy>(cfg.model, cfg.seed);
  }
  return pol_ptr;
}

// The auxiliary goal loss (BcConfig::aux_goal): its weight, where this part's unweighted loss
// is added (may be null), and the successful-episode count it divides by (0: the batch's own).
struct GoalTerm {
  double weight = 0;
  double* loss = nullptr;
  double gsum = 0;
};

// One batch's masked MSE on the action chunk (plus the goal term's gradient when it has a
// weight); leaves its gradient in pol (zeroed first).
//   out.mean, b.target, b.mask: (B, H * action_dim); the loss is over the valid steps only.
// msum > 0 is the valid-step count the loss divides by (a rank's rows of a larger batch
// divide by the whole batch's); 0 counts b's own.
double bc_loss_and_grad(policy::Policy& pol, const BcBatch& b, policy::Activations<float>& act, double msum = 0,
                        GoalTerm goal = {}) {
  pol.zero_grad();
  if (b.batch.batch == 0) return 0;  // a rank with no rows of this step's batch
  auto out = pol.forward(b.batch, act);
  double loss = 0;
  if (msum <= 0)
    for (float m : b.mask) msum += m;
  msum = std::max(1.0, msum);
  policy::OutputGrad<float> g;
  g.d_mean.resize(out.mean.size());
  for (size_t i = 0; i < out.mean.size(); ++i) {
    double d = (out.mean[i] - b.target[i]) * b.mask[i];
    loss += d * d;
    g.d_mean[i] = static_cast<float>(2 * d / msum);
  }
  loss /= msum;
  if (goal.weight > 0) {
    constexpr int G = policy::PolicyConfig::kGoalDim;
    constexpr double kPerMetre = 10.0;  // decimetres: the goal scene's targets lie 1-4 dm apart
    double gsum = goal.gsum;
    if (gsum <= 0)
      for (float m : b.goal_mask) gsum += m;
    const double n = G * std::max(1.0, gsum);
    double gl = 0;
    g.d_goal.resize(out.goal.size());
    for (size_t i = 0; i < out.goal.size(); ++i) {
      const double d = kPerMetre * (out.goal[i] - b.goal[i]) * b.goal_mask[i / G];
      gl += d * d / n;
      g.d_goal[i] = static_cast<float>(goal.weight * 2 * d * kPerMetre / n);
    }
    if (goal.loss) *goal.loss += gl;
  }
  pol.backward(act, g);
  return loss;
}

// Under mpirun: the batch's loss and gradient with its `parts` parts dealt to ranks
// (learn/data_parallel.h): the bits of one process's forward and backward with
// Activations::batch_parts = parts. Returns this rank's parts' share of the loss; adds the
// time spent in the gather to *gather_seconds.
double dealt_loss_and_grad(policy::Policy& pol, const BcBatch& b, int parts, policy::Activations<float>& act,
                           std::vector<float>& buf, double* gather_seconds, GoalTerm goal) {
  double msum = 0, loss = 0;
  for (float m : b.mask) msum += m;
  for (float m : b.goal_mask) goal.gsum += m;
  const auto ranges = batch_part_ranges(b.batch.batch, parts);
  act.batch_parts = 1;
  buf.clear();
  for (size_t t = 0; t < ranges.size(); ++t) {
    if (!ranks::mine(t)) continue;
    loss += bc_loss_and_grad(pol, bc_rows(b, ranges[t].first, ranges[t].second), act, msum, goal);
    buf.insert(buf.end(), pol.params().grad(), pol.params().grad() + pol.params().size());
  }
  sum_part_grads(pol, static_cast<int>(ranges.size()), buf, gather_seconds);
  return loss;
}

// After the last step: final_raw.ckpt (with a weight average), the optional evaluation on
// the demonstrations' tasks, and final.ckpt with its manifest; returns final.ckpt's path.
std::string finish_bc(const BcConfig& cfg, const std::string& run_dir, bool quiet, const DemoSet& data,
                      long demo_eps, long demo_steps, const policy::Policy& pol, const policy::Policy* ema,
                      const policy::Tokenizer& tok) {
  nlohmann::json manifest = {{"name", "sieve-policy"},
                             {"stage", "bc"},
                             {"config", cfg.to_json()},
                             {"demonstrations", {{"episodes", demo_eps}, {"steps", demo_steps}}}};
  if (cfg.dagger.rounds > 0)
    manifest["dagger"] = {{"rounds", cfg.dagger.rounds},
                          {"episodes", static_cast<long>(data.episodes.size()) - demo_eps},
                          {"steps", static_cast<long>(data.samples.size()) - demo_steps}};
  if (ema) {  // the last iterate beside the average, for comparison
    nlohmann::json raw = manifest;
    raw["weights"] = "last iterate (final.ckpt holds the weight average)";
    if (ranks::root()) policy::save_checkpoint(run_dir + "/final_raw.ckpt", pol, tok, raw.dump());
    manifest["weights"] = "exponential moving average, decay " + std::to_string(cfg.ema_decay);
  }
  // From here on the policy is the one final.ckpt holds.
  const policy::Policy& out_pol = ema ? *ema : pol;
  if (cfg.eval_episodes > 0) {
    eval::EvalGrid g;
    g.tasks = demo_tasks(data);
    g.keep_ratios = {cfg.eval_keep};
    g.episodes = cfg.eval_episodes;
    g.workers = cfg.workers;
    auto rep = eval::evaluate_to_json(out_pol, tok, g, run_dir + "/eval.json", quiet);
    auto j = rep.to_json();
    int ok = 0, n = 0;
    for (auto& c : rep.cells) {
      ok += c.successes;
      n += c.episodes;
      if (ranks::root()) spdlog::info("eval {:<20} {:>3}/{:<3} keep {:.2f}", c.task, c.successes, c.episodes, c.keep_ratio);
    }
    manifest["evaluation"] = {{"episodes", n}, {"successes", ok}, {"success_rate", n ? double(ok) / n : 0.0},
                              {"keep_ratio", cfg.eval_keep}, {"seed", g.seed}, {"cells", j["cells"]}};
    if (ranks::root()) spdlog::info("eval: {}/{} = {:.1f}% at keep {:.2f}", ok, n, n ? 100.0 * ok / n : 0.0, cfg.eval_keep);
  }
  std::string final_path = run_dir + "/final.ckpt";
  if (ranks::root()) policy::save_checkpoint(final_path, out_pol, tok, manifest.dump());
  return final_path;
}

// The weight average (BcConfig::ema_decay; null when off): the starting weights, or on a
// resumed run (start > 0) the average last.ckpt holds among its extra groups.
std::unique_ptr<policy::Policy> start_ema(const BcConfig& cfg, const policy::Policy& pol, long start,
                                          const std::vector<policy::TensorGroup>& extra, const std::string& run_dir) {
  if (!(cfg.ema_decay > 0)) return nullptr;
  auto ema = std::make_unique<policy::Policy>(pol);
  if (start > 0) {
    auto it = std::find_if(extra.begin(), extra.end(), [](const policy::TensorGroup& g) { return g.name == "ema"; });
    if (it == extra.end()) throw std::runtime_error("bc: " + run_dir + "/last.ckpt has no weight average (ema)");
    policy::from_group(*it, ema->params(), run_dir + "/last.ckpt ema");
  }
  return ema;
}

// Expert-relabelled rounds (BcConfig::dagger): round r's data is used from step start(r) on.
// A round is collected with the policy as it then is and kept in RUN/dagger/round_<r>.demo,
// which a resumed run reads back instead of collecting it again.
struct DaggerRounds {
  const BcConfig& cfg;
  const std::string dir;
  bool quiet;
  RunState& state;

  auto start(int r) const { return cfg.steps + r * cfg.dagger.steps_per_round; }

  // Adds round r's episodes to data, collecting them first unless its file exists.
  void ensure(int r, const policy::Policy& pol, const policy::Tokenizer& tok, DemoSet& data) const {
    std::string path = dir + "/round_" + std::to_string(r) + ".demo";
    std::vector<sim::DemoEpisode> eps;
    if (std::filesystem::exists(path)) {
      eps = sim::read_demo_file(path);
    } else {
      DaggerRound dr;
      dr.tasks = demo_tasks(data);
      dr.episodes_per_task = cfg.dagger.episodes_per_task;
      dr.beta = cfg.dagger.rounds > 1 ? cfg.dagger.beta * (1.0 - double(r) / (cfg.dagger.rounds - 1)) : cfg.dagger.beta;
      dr.keep_lo = cfg.keep_lo;
      dr.keep_hi = cfg.keep_hi;
      dr.seed = cfg.dagger.seed + static_cast<uint64_t>(r) * 100000;
      dr.workers = cfg.workers;
      Progress rbar("dagger " + std::to_string(r), static_cast<long>(dr.tasks.size() * dr.episodes_per_task),
                    quiet || !ranks::root());
      int ok = 0;
      eps = collect_dagger(pol, tok, dr, [&](bool s) {
        ok += s;
        rbar.tick(1, std::to_string(ok) + " ok");
      });
      rbar.finish();
      // Under mpirun every rank collects the round itself (the same episodes: they depend
      // on the seeds and the weights alone) and rank 0 writes it.
      if (ranks::root()) {
        make_dirs(dir);
        sim::write_demo_file(path, eps);
      }
      state.log({{"step", start(r)}, {"dagger_round", r}, {"beta", dr.beta},
                 {"rollout_success", eps.empty() ? 0.0 : double(ok) / eps.size()}, {"episodes", eps.size()}});
      if (ranks::root()) spdlog::info("dagger round {}: {}/{} rollouts succeeded (beta {:.2f})", r, ok, eps.size(), dr.beta);
    }
    data.add(std::move(eps));
  }
};

// The batch of a step: it depends only on (seed, step), so a resumed run sees the same data.
BcBatch draw_batch(const BcConfig& cfg, const DemoSet& data, const policy::Tokenizer& tok, long step,
                   const BatchDraws& draws) {
  sim::Rng rng(cfg.seed * 1000003ull + static_cast<uint64_t>(step));
  std::vector<int> ids(cfg.batch);
  for (auto& i : ids) i = static_cast<int>(rng() % data.samples.size());
  return make_bc_batch(data, ids, tok, cfg.model, rng, draws);
}

// The sums over the steps since the last metrics row (BcConfig::log_every).
struct LogWindow {
  double loss = 0, goal = 0, gather_s = 0;
  int n = 0;
  std::chrono::steady_clock::time_point since = std::chrono::steady_clock::now();

  // The metrics row of the window ending with step `step` (whose learning rate and gradient
  // norm it shows), the ranks' shares of the losses summed first under mpirun; starts the
  // next window.
  nlohmann::json close(long step, double rate, double gnorm, const BcConfig& cfg) {
    auto now = std::chrono::steady_clock::now();
    double sec = std::chrono::duration<double>(now - since).count();
    since = now;
    if (ranks::size() > 1) {  // each rank summed its parts' share of the losses
      const double mine[2] = {loss, goal};
      double sum[2] = {0, 0};
      for (const auto& part : ranks::all_gather(std::string(reinterpret_cast<const char*>(mine), sizeof mine))) {
        double l[2] = {0, 0};
        std::memcpy(l, part.data(), std::min(part.size(), sizeof l));
        sum[0] += l[0];
        sum[1] += l[1];
      }
      loss = sum[0];
      goal = sum[1];
    }
    nlohmann::json row = {{"step", step + 1},
                          {"loss", loss / n},
                          {"lr", rate},
                          {"grad_norm", gnorm},
                          {"samples_per_s", n * cfg.batch / std::max(1e-9, sec)}};
    if (cfg.aux_goal > 0) row["goal_loss"] = goal / n;  // dm^2, before the weight
    if (ranks::size() > 1) {  // rank 0's wait in the gradients' all-gather, per step
      row["gather_ms_per_step"] = 1000 * gather_s / n;
      row["ranks"] = ranks::size();
    }
    gather_s = 0;
    loss = 0;
    goal = 0;
    n = 0;
    return row;
  }
};

}  // namespace

std::string train_bc(const BcConfig& cfg_in, const std::string& run_dir, bool quiet, long stop_at) {
  BcConfig cfg = cfg_in;
  make_dirs(run_dir);
  DemoSet data = DemoSet::load_dir(cfg.demos);
  policy::Tokenizer tok = task_tokenizer();
  std::unique_ptr<policy::Policy> pol_ptr = start_policy(cfg, data, tok);
  policy::Policy& pol = *pol_ptr;
  if (ranks::root())
    spdlog::info("bc: {} episodes, {} steps of demonstrations, vocabulary {}{}", data.episodes.size(),
                 data.samples.size(), tok.size(),
                 ranks::size() > 1 ? ", each batch's parts dealt to " + std::to_string(ranks::size()) + " ranks" : "");
  const long demo_eps = static_cast<long>(data.episodes.size()), demo_steps = static_cast<long>(data.samples.size());

  policy::AdamWConfig ac;
  ac.weight_decay = cfg.weight_decay;
  policy::AdamW opt(pol.params(), ac);
  RunState state(run_dir, cfg.to_json());
  std::vector<policy::TensorGroup> extra;
  long start = state.resume(pol, opt, &extra);
  if (start > 0 && ranks::root()) spdlog::info("bc: resuming at step {}", start);
  // The weight average starts at the starting weights, or continues from last.ckpt.
  std::unique_ptr<policy::Policy> ema = start_ema(cfg, pol, start, extra, run_dir);
  auto save_state = [&](long step) {
    // Every rank holds the same weights (the same reduced gradient, the same update); a
    // rank whose weights differ stops the run before a checkpoint mixes them.
    if (ranks::size() > 1)
      ranks::same_everywhere(crc32_of(pol.params().data(), pol.params().size() * sizeof(float)),
                             "bc: the weights at step " + std::to_string(step));
    std::vector<policy::TensorGroup> groups;
    if (ema) groups.push_back(policy::to_group("ema", ema->params()));
    state.save(pol, opt, tok, step, groups);
  };

  const long total = cfg.total_steps();
  const DaggerRounds rounds{cfg, run_dir + "/dagger", quiet, state};
  for (int r = 0; r < cfg.dagger.rounds && rounds.start(r) < start; ++r) rounds.ensure(r, pol, tok, data);

  policy::LrSchedule lr{policy::LrShape::kCosine, cfg.lr, cfg.min_lr, cfg.warmup, total};
  policy::Activations<float> act;
  Progress bar("bc", total - start, quiet || !ranks::root());
  // Under mpirun every rank builds the whole batch (the same bytes as one process) and runs
  // forward and backward on its parts of it; the gradients are gathered and summed in part
  // order, and clipping and the update then run alike on every rank.
  if (ranks::root() && ranks::size() > std::min(cfg.batch, cfg.batch_parts))
    spdlog::warn("bc: {} ranks, but a batch splits into {} parts (batch_parts): ranks {}.. wait during BC; a larger "
                 "batch_parts uses them (and changes the run's bytes)",
                 ranks::size(), std::min(cfg.batch, cfg.batch_parts), std::min(cfg.batch, cfg.batch_parts));
  act.batch_parts = cfg.batch_parts;
  policy::Activations<float> part_act;
  std::vector<float> part_grads;
  LogWindow window;
  const BatchDraws draws{cfg.keep_lo,      cfg.keep_hi, cfg.noise_sigma, cfg.shift_pixels, cfg.preference == "random",
                         cfg.state_dropout};
  for (long step = start; step < total; ++step) {
    for (int r = 0; r < cfg.dagger.rounds; ++r)
      if (step == rounds.start(r)) rounds.ensure(r, pol, tok, data);
    BcBatch b = draw_batch(cfg, data, tok, step, draws);
    const GoalTerm goal{cfg.aux_goal, &window.goal};
    const double loss = ranks::size() == 1
                            ? bc_loss_and_grad(pol, b, act, 0, goal)
                            : dealt_loss_and_grad(pol, b, cfg.batch_parts, part_act, part_grads, &window.gather_s, goal);
    double gnorm = policy::clip_grad_norm(pol.params(), cfg.grad_clip);
    double rate = lr.at(step);
    opt.step(pol.params(), rate);
    if (ema) {
      const double t = static_cast<double>(step);
      const double d = std::min(cfg.ema_decay, (1 + t) / (10 + t));
      pol.params().polyak_into(ema->params(), static_cast<float>(1 - d));
    }
    window.loss += loss;
    ++window.n;
    bar.tick(1, "loss " + std::to_string(loss).substr(0, 6));
    if ((step + 1) % cfg.log_every == 0 || step + 1 == total) state.log(window.close(step, rate, gnorm, cfg));
    if ((step + 1) % cfg.ckpt_every == 0 && step + 1 < total) save_state(step + 1);
    if (stop_at > 0 && step + 1 == stop_at && step + 1 < total) {
      save_state(step + 1);
      bar.finish();
      throw TrainingStopped("stopped at step " + std::to_string(stop_at) + "; run again to resume");
    }
  }
  bar.finish();
  save_state(total);

  return finish_bc(cfg, run_dir, quiet, data, demo_eps, demo_steps, pol, ema.get(), tok);
}

}  // namespace sieve::learn
