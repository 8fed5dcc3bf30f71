// Pruning-aware GRPO: rollout recording, group-relative advantages and the clipped-surrogate update.
#include "learn/grpo.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <thread>

#include "common/binio.h"
#include "common/files.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "common/worker_pool.h"
#include "eval/controller.h"
#include "eval/episode_workers.h"
#include "eval/threads.h"
#include "learn/bc.h"
#include "learn/config.h"
#include "learn/data_parallel.h"
#include "learn/run_state.h"
#include "policy/checkpoint.h"
#include "policy/distribution.h"
#include "policy/optim.h"
#include "sim/runner.h"

namespace sieve::learn {

using eval::mix_seed;
using eval::observation_to_batch;
using eval::run_workers;
using eval::SingleThreadOmp;

namespace {

const char* mode_name(UpdateMode m) {
  return m == UpdateMode::kReplay ? "replay" : m == UpdateMode::kFullTokens ? "full_tokens" : "mismatch";
}

// One decision of a rollout: what the policy saw, how it pruned, what it sampled.
struct ChunkSample {
  int group = 0, member = 0, index = 0;
  std::vector<uint8_t> images;  // front then wrist
  std::array<float, 4> state{};
  std::vector<int32_t> tokens;
  std::array<float, 2> pref{};
  policy::PruneConfig prune;  // explicit k and the noise seed used in the rollout
  double keep_ratio = 1;
  std::vector<float> u;  // pre-tanh sample of the chunk (H*A)
  int valid = 0;         // actions of the chunk actually executed
  float old_logp = 0;    // log-prob of the executed part at rollout time
};

// Samples whole chunks, executes them, and records every decision.
class GrpoController : public sim::Controller {
 public:
  GrpoController(const policy::Policy& p, const policy::Tokenizer& tok, double sigma)
      : p_(p), tok_(tok), sigma_(sigma), rng_(1) {}
  void start(int group, int member, uint64_t seed, std::pair<double, double> keep,
             std::vector<ChunkSample>* out) {
    group_ = group;
    member_ = member;
    rng_ = policy::Rng(seed);
    keep_ = keep;
    out_ = out;
  }
  void begin(sim::Env& env, const sim::EpisodeSpec&) override {
    tokens_ = tok_.encode(env.instruction(), p_.config().max_instr_len);
    queue_.clear();
    index_ = 0;
  }
  sim::Action act(sim::Env& env, const sim::Observation&) override {
    if (queue_.empty()) {
      const sim::Observation& obs = env.observe_images();
      const auto& c = p_.config();
      double rho = keep_.first + (keep_.second - keep_.first) * rng_.uniform();
      policy::PruneConfig pc;
      pc.keep_ratio = rho;
      pc.noise = sigma_ > 0;
      pc.sigma = sigma_;
      pc.seed = rng_.next_u64();
      observation_to_batch(obs, tokens_, {0.5f, 0.5f}, pc, batch_);
      auto out = p_.forward(batch_, act_);
      ChunkSample s;
      s.group = group_;
      s.member = member_;
      s.index = index_++;
      s.images = batch_.images_u8;
      s.state = obs.state;
      s.tokens = tokens_;
      s.pref = {0.5f, 0.5f};
      s.prune = pc;
      s.prune.k = static_cast<int>(out.kept[0].size());  // replayable budget
      s.keep_ratio = rho;
      const int n = c.chunk * c.action_dim;
      s.u.resize(n);
      std::vector<float> a(n);
      policy::squashed_sample<float>(out.mu.data(), out.log_std.data(), n, rng_, s.u.data(), a.data());
      out_->push_back(std::move(s));
      for (int h = 0; h < c.chunk; ++h) {
        sim::Action x{};
        for (int k = 0; k < c.action_dim && k < 4; ++k) x[k] = a[h * c.action_dim + k];
        queue_.push_back(x);
      }
      mu_ = out.mu;
      log_std_ = out.log_std;
    }
    out_->back().valid++;
    sim::Action x = queue_.front();
    queue_.pop_front();
    return x;
  }
  // The rollout-time log-prob of the executed part of the last chunk.
  void finish_chunk() {
    if (out_->empty()) return;
    auto& s = out_->back();
    const int n = s.valid * p_.config().action_dim;
    s.old_logp = policy::squashed_log_prob<float>(mu_.data(), log_std_.data(), s.u.data(), n);
  }
  // Called before each new chunk and at the end of the episode.
  size_t pending() const { return queue_.size(); }

 private:
  const policy::Policy& p_;
  const policy::Tokenizer& tok_;
  double sigma_;
  policy::Rng rng_;
  std::pair<double, double> keep_;
  std::vector<ChunkSample>* out_ = nullptr;
  int group_ = 0, member_ = 0, index_ = 0;
  std::vector<int32_t> tokens_;
  std::deque<sim::Action> queue_;
  policy::PolicyBatch batch_;
  policy::Activations<float> act_;
  std::vector<float> mu_, log_std_;
};

// Wraps the controller so that a chunk's log-prob is fixed once its executed length is known.
class FinishingController : public sim::Controller {
 public:
  explicit FinishingController(GrpoController& c) : c_(c) {}
  void begin(sim::Env& env, const sim::EpisodeSpec& s) override { c_.begin(env, s); }
  sim::Action act(sim::Env& env, const sim::Observation& obs) override {
    if (c_.pending() == 0 && started_) c_.finish_chunk();
    started_ = true;
    return c_.act(env, obs);
  }
  void end() {
    if (started_) c_.finish_chunk();
    started_ = false;
  }

 private:
  GrpoController& c_;
  bool started_ = false;
};

// The last metrics row of a run directory (the iteration a resumed run starts after).
nlohmann::json last_metrics_row(const std::string& run_dir) {
  std::ifstream in(run_dir + "/metrics.jsonl");
  std::string line, last;
  while (std::getline(in, line))
    if (!line.empty()) last = line;
  if (last.empty()) return nullptr;
  return nlohmann::json::parse(last, nullptr, false);
}

}  // namespace

TaskSampler::TaskSampler(std::vector<std::string> tasks, bool adaptive, uint64_t seed)
    : tasks_(std::move(tasks)), adaptive_(adaptive), seed_(seed) {
  if (tasks_.empty()) throw std::invalid_argument("grpo: no tasks to sample");
  for (const auto& t : tasks_) p_[t] = 0.5;
}

double TaskSampler::weight(const std::string& task) const {
  double p = p_.at(task);
  return p * (1 - p) + 0.02;
}

std::vector<std::string> TaskSampler::pick(long iteration, int groups) const {
  std::vector<std::string> out;
  if (!adaptive_) {
    for (int g = 0; g < groups; ++g) out.push_back(tasks_[(iteration * groups + g) % tasks_.size()]);
    return out;
  }
  policy::Rng rng(mix_seed(seed_ ^ 0x7A5C5A3Dull, static_cast<uint64_t>(iteration)));
  std::vector<std::string> left;
  for (int g = 0; g < groups; ++g) {
    if (left.empty()) left = tasks_;
    double total = 0;
    for (const auto& t : left) total += weight(t);
    double u = rng.uniform() * total;
    size_t i = 0;
    for (; i + 1 < left.size(); ++i) {
      u -= weight(left[i]);
      if (u < 0) break;
    }
    out.push_back(left[i]);
    left.erase(left.begin() + static_cast<long>(i));
  }
  return out;
}

void TaskSampler::observe(const std::string& task, double group_mean) {
  double& p = p_.at(task);
  p = 0.5 * (p + group_mean);
}

nlohmann::json TaskSampler::to_json() const {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [t, p] : p_) j[t] = p;
  return j;
}

void TaskSampler::restore(const nlohmann::json& j) {
  if (!j.is_object()) return;
  for (auto& [t, p] : p_)
    if (j.contains(t) && j[t].is_number()) p = j[t].get<double>();
}

GrpoConfig GrpoConfig::from_json(const nlohmann::json& j) {
  check_keys(j, {"stage", "init", "tasks", "iterations", "groups_per_iter", "group_size", "minibatch", "batch_parts",
                 "epochs", "lr", "clip_low", "clip_high", "grad_clip", "noise_sigma", "dynamic_filter", "update",
                 "fixed_keep", "task_sampling", "init_log_std", "snapshot_every", "workers", "seed"},
             "grpo config");
  GrpoConfig c;
  try {
    read_key(j, "init", c.init);
    read_key(j, "tasks", c.tasks);
    read_key(j, "iterations", c.iterations);
    read_key(j, "groups_per_iter", c.groups_per_iter);
    read_key(j, "group_size", c.group_size);
    read_key(j, "minibatch", c.minibatch);
    read_key(j, "batch_parts", c.batch_parts);
    read_key(j, "epochs", c.epochs);
    read_key(j, "lr", c.lr);
    read_key(j, "clip_low", c.clip_low);
    read_key(j, "clip_high", c.clip_high);
    read_key(j, "grad_clip", c.grad_clip);
    read_key(j, "noise_sigma", c.noise_sigma);
    read_key(j, "dynamic_filter", c.dynamic_filter);
    read_key(j, "fixed_keep", c.fixed_keep);
    read_key(j, "task_sampling", c.task_sampling);
    read_key(j, "snapshot_every", c.snapshot_every);
    if (j.contains("init_log_std") && !j["init_log_std"].is_null()) c.init_log_std = j["init_log_std"].get<double>();
    read_key(j, "workers", c.workers);
    read_key(j, "seed", c.seed);
    std::string u = j.value("update", std::string("replay"));
    if (u == "replay") c.update = UpdateMode::kReplay;
    else if (u == "full_tokens") c.update = UpdateMode::kFullTokens;
    else if (u == "mismatch") c.update = UpdateMode::kMismatch;
    else throw std::invalid_argument("grpo config: update must be replay, full_tokens or mismatch");
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("grpo config: ") + e.what());
  }
  if (c.iterations < 1 || c.groups_per_iter < 1 || c.group_size < 2 || c.minibatch < 1 || c.epochs < 1)
    throw std::invalid_argument("grpo config: iterations, groups, minibatch, epochs >= 1 and group_size >= 2");
  if (c.fixed_keep > 1) throw std::invalid_argument("grpo config: fixed_keep must be <= 1");
  if (c.batch_parts < 1 || c.batch_parts > c.minibatch)
    throw std::invalid_argument("grpo config: batch_parts must lie in 1..minibatch");
  if (c.task_sampling != "round_robin" && c.task_sampling != "adaptive")
    throw std::invalid_argument("grpo config: task_sampling must be round_robin or adaptive");
  if (c.init_log_std && !(*c.init_log_std >= -10 && *c.init_log_std <= 2))
    throw std::invalid_argument("grpo config: init_log_std must be in [-10, 2]");
  if (c.snapshot_every < 0) throw std::invalid_argument("grpo config: snapshot_every must be >= 0");
  for (const auto& t : c.tasks) sim::make_task(t);
  return c;
}

nlohmann::json GrpoConfig::to_json() const {
  nlohmann::json j = {{"stage", "grpo"},           {"init", init},
          {"tasks", tasks},            {"iterations", iterations},
          {"groups_per_iter", groups_per_iter}, {"group_size", group_size},
          {"minibatch", minibatch},    {"epochs", epochs},
          {"lr", lr},                  {"clip_low", clip_low},
          {"clip_high", clip_high},    {"grad_clip", grad_clip},
          {"noise_sigma", noise_sigma}, {"dynamic_filter", dynamic_filter},
          {"update", mode_name(update)}, {"fixed_keep", fixed_keep},
          {"workers", workers},        {"seed", seed}};
  // Written only when set, so that a run started before these options existed resumes.
  if (task_sampling != "round_robin") j["task_sampling"] = task_sampling;
  if (snapshot_every > 0) j["snapshot_every"] = snapshot_every;
  if (init_log_std) j["init_log_std"] = *init_log_std;
  if (batch_parts != 2) j["batch_parts"] = batch_parts;
  return j;
}

std::pair<double, double> GrpoConfig::keep_range(double progress) const {
  if (fixed_keep > 0) return {fixed_keep, fixed_keep};
  if (progress < 0.1) return {0.75, 1.0};
  if (progress < 0.2) return {0.5, 0.75};
  return {0.25, 0.5};
}

namespace {

// One rollout: member `member` of group `group` on `task`; a group's members share the initial
// state (init_seed) and differ in their sampling (sample_seed).
struct RolloutJob {
  int group, member;
  std::string task;
  uint64_t init_seed, sample_seed;
};

// What one iteration's rollouts recorded: each job's decisions and its reward (1 on success).
struct Rollouts {
  std::vector<RolloutJob> jobs;
  std::vector<std::vector<ChunkSample>> per_job;
  std::vector<double> reward;
  double share_seconds = 0;  // under mpirun: the all-gather of the ranks' rollouts (waiting included)
  size_t share_bytes = 0;     // and the bytes this rank received
};

// The decisions the update learns from, each with its member's group-relative advantage.
struct Advantages {
  std::vector<const ChunkSample*> samples;
  std::vector<double> sample_adv;
  int kept_groups = 0;
  double success = 0;  // mean reward over every rollout
};

// Running sums over one iteration's minibatches, for its metrics row.
struct UpdateStats {
  double kl_sum = 0, kl_max = 0, clip_sum = 0, loss_sum = 0, kl_first = 0;
  int n_mb = 0;
};

// The G = group_size rollouts of each of the iteration's groups, group by group.
std::vector<RolloutJob> make_rollout_jobs(const GrpoConfig& cfg, long it, const std::vector<std::string>& group_tasks) {
  std::vector<RolloutJob> jobs;
  for (int g = 0; g < cfg.groups_per_iter; ++g) {
    const std::string& task = group_tasks[g];
    uint64_t init_seed = mix_seed(cfg.seed, it * 1000 + g) % 1000000;
    for (int m = 0; m < cfg.group_size; ++m) jobs.push_back({g, m, task, init_seed, mix_seed(mix_seed(cfg.seed, it), g * 100 + m)});
  }
  return jobs;
}

constexpr char kRolloutMagic[9] = "SIEVEGRR";
constexpr char kSamplesMagic[9] = "SIEVEGRS";

// One rollout on the calling thread's controller and Envs, its decisions into `out`; returns
// its reward.
double rollout(const policy::Policy& pol, GrpoController& ctl, std::map<std::string, std::unique_ptr<sim::Env>>& envs,
               const RolloutJob& job, std::pair<double, double> keep, std::vector<ChunkSample>& out) {
  auto& env = envs[job.task];
  if (!env) {
    sim::EnvConfig ec;
    ec.image_size = pol.config().image_size;
    ec.lazy_images = true;
    env = std::make_unique<sim::Env>(job.task, ec);
  }
  FinishingController fin(ctl);
  ctl.start(job.group, job.member, job.sample_seed, keep, &out);
  sim::EpisodeSpec spec;
  spec.task = job.task;
  spec.seed = job.init_seed;
  auto res = sim::run_episode(*env, fin, spec, false);
  fin.end();
  return res.success ? 1.0 : 0.0;
}

// A rollout job's request after the policy file's path.
void put_rollout_job(BinaryWriter& w, const RolloutJob& job, std::pair<double, double> keep, double sigma) {
  w.put_string(job.task);
  w.put<int32_t>(job.group);
  w.put<int32_t>(job.member);
  w.put<uint64_t>(job.init_seed);
  w.put<uint64_t>(job.sample_seed);
  w.put<double>(keep.first);
  w.put<double>(keep.second);
  w.put<double>(sigma);
}

// One rollout's reward and decisions, into a container (a worker's reply, a rank's share).
void put_rollout(BinaryWriter& w, double reward, const std::vector<ChunkSample>& out) {
  w.put<double>(reward);
  w.put<uint64_t>(out.size());
  for (const auto& s : out) {
    w.put<int32_t>(s.group);
    w.put<int32_t>(s.member);
    w.put<int32_t>(s.index);
    w.put_vector(s.images);
    w.put(s.state);
    w.put_vector(s.tokens);
    w.put(s.pref);
    w.put<double>(s.prune.keep_ratio);
    w.put<int32_t>(s.prune.k);
    w.put<uint8_t>(s.prune.noise ? 1 : 0);
    w.put<double>(s.prune.sigma);
    w.put<uint64_t>(s.prune.seed);
    w.put<int32_t>(static_cast<int32_t>(s.prune.ranking));
    w.put<double>(s.keep_ratio);
    w.put_vector(s.u);
    w.put<int32_t>(s.valid);
    w.put<float>(s.old_logp);
  }
}

// The worker's side of a rollout: its reward, then every decision.
void serve_rollout(const eval::WorkerPolicy& wp, BinaryReader& r, BinaryWriter& w) {
  static std::map<std::string, std::unique_ptr<sim::Env>> envs;
  RolloutJob job;
  job.task = r.get_string();
  job.group = r.get<int32_t>();
  job.member = r.get<int32_t>();
  job.init_seed = r.get<uint64_t>();
  job.sample_seed = r.get<uint64_t>();
  std::pair<double, double> keep;
  keep.first = r.get<double>();
  keep.second = r.get<double>();
  const double sigma = r.get<double>();
  GrpoController ctl(*wp.pol, wp.ck->tokenizer, sigma);
  std::vector<ChunkSample> out;
  const double reward = rollout(*wp.pol, ctl, envs, job, keep, out);
  put_rollout(w, reward, out);
}

const PoolJobKind rollout_kind("grpo_rollout", kRolloutMagic, kSamplesMagic, 1, eval::on_worker_policy(serve_rollout));

// put_rollout's counterpart: the reward, and the decisions into out.
double get_rollout(BinaryReader& r, std::vector<ChunkSample>& out) {
  const double reward = r.get<double>();
  const uint64_t n = r.get<uint64_t>();
  if (n > r.remaining()) r.fail("more decisions than bytes");
  out.resize(n);
  for (auto& s : out) {
    s.group = r.get<int32_t>();
    s.member = r.get<int32_t>();
    s.index = r.get<int32_t>();
    s.images = r.get_vector<uint8_t>();
    s.state = r.get<std::array<float, 4>>();
    s.tokens = r.get_vector<int32_t>();
    s.pref = r.get<std::array<float, 2>>();
    s.prune.keep_ratio = r.get<double>();
    s.prune.k = r.get<int32_t>();
    s.prune.noise = r.get<uint8_t>() != 0;
    s.prune.sigma = r.get<double>();
    s.prune.seed = r.get<uint64_t>();
    s.prune.ranking = static_cast<policy::Ranking>(r.get<int32_t>());
    s.keep_ratio = r.get<double>();
    s.u = r.get_vector<float>();
    s.valid = r.get<int32_t>();
    s.old_logp = r.get<float>();
  }
  return reward;
}

// Step 1: runs every job, recording each decision with its keep ratio drawn from `keep`: on
// the pool's worker processes (which load this iteration's weights from a file), or on
// cfg.workers threads without one.
Rollouts run_rollouts(const policy::Policy& pol, const policy::Tokenizer& tok, const GrpoConfig& cfg,
                      std::pair<double, double> keep, std::vector<RolloutJob> jobs, WorkerPool* pool) {
  Rollouts r;
  r.jobs = std::move(jobs);
  r.per_job.resize(r.jobs.size());
  r.reward.assign(r.jobs.size(), 0);
  auto name = [&](size_t j) {
    return "rollout " + r.jobs[j].task + " group " + std::to_string(r.jobs[j].group) + " member " +
           std::to_string(r.jobs[j].member);
  };
  // Under mpirun each rank runs the rollouts dealt to it (j % ranks) and the ranks share them.
  std::vector<size_t> local;
  for (size_t j = 0; j < r.jobs.size(); ++j)
    if (ranks::mine(j)) local.push_back(j);
  if (pool) {
    eval::PolicyFile file(pol, tok);
    std::vector<PoolJob> pj;
    for (size_t j : local)
      pj.push_back(eval::policy_job(
          rollout_kind, file.path(), [&](BinaryWriter& w) { put_rollout_job(w, r.jobs[j], keep, cfg.noise_sigma); },
          name(j)));
    rollout_kind.run(*pool, pj, [&](size_t k, BinaryReader& reply) {
      const size_t j = local[k];
      r.reward[j] = get_rollout(reply, r.per_job[j]);
    });
  } else {
    std::atomic<size_t> next{0};
    run_workers(cfg.workers, [&] {
      SingleThreadOmp one_thread;
      GrpoController ctl(pol, tok, cfg.noise_sigma);
      std::map<std::string, std::unique_ptr<sim::Env>> envs;
      for (size_t k; (k = next++) < local.size();)
        r.reward[local[k]] = rollout(pol, ctl, envs, r.jobs[local[k]], keep, r.per_job[local[k]]);
    });
  }
  // Under mpirun every rank gets every rank's rollouts, so that each runs the same update on the
  // same data and the weights stay identical everywhere.
  if (ranks::size() > 1) {
    const auto t0 = std::chrono::steady_clock::now();
    r.share_bytes = ranks::share_dealt(
        local, r.jobs.size(), [&](BinaryWriter& w, size_t j) { put_rollout(w, r.reward[j], r.per_job[j]); },
        [&](BinaryReader& rd, size_t j) { r.reward[j] = get_rollout(rd, r.per_job[j]); }, "rollouts");
    r.share_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return r;
}

// Step 2: group-relative advantages (reward - group mean) / (sd + 1e-6); with dynamic_filter,
// groups whose members all agree are dropped. Each group's mean informs the task sampler.
Advantages group_advantages(const GrpoConfig& cfg, const Rollouts& r, const std::vector<std::string>& group_tasks,
                            TaskSampler& sampler) {
  Advantages a;
  std::vector<double> adv(r.jobs.size(), 0);
  for (double x : r.reward) a.success += x;
  a.success /= r.jobs.size();
  for (int g = 0; g < cfg.groups_per_iter; ++g) {
    double mean = 0, var = 0;
    const int G = cfg.group_size;
    for (int m = 0; m < G; ++m) mean += r.reward[g * G + m];
    mean /= G;
    sampler.observe(group_tasks[g], mean);
    for (int m = 0; m < G; ++m) var += (r.reward[g * G + m] - mean) * (r.reward[g * G + m] - mean);
    double sd = std::sqrt(var / (G - 1));
    bool degenerate = sd < 1e-12;
    if (cfg.dynamic_filter && degenerate) continue;
    ++a.kept_groups;
    for (int m = 0; m < G; ++m) {
      size_t j = g * G + m;
      adv[j] = (r.reward[j] - mean) / (sd + 1e-6);
      for (const auto& s : r.per_job[j]) {
        a.samples.push_back(&s);
        a.sample_adv.push_back(adv[j]);
      }
    }
  }
  return a;
}

// The minibatch of samples order[b0, b1) (B = b1 - b0): images, tokens, state (B, 4),
// preference (B, 2) and the pruning to apply: as in the rollout (replay), every token
// (full_tokens), or another budget and noise seed (mismatch).
policy::PolicyBatch update_batch(const GrpoConfig& cfg, const Advantages& a, const std::vector<size_t>& order, size_t b0,
                                 size_t b1) {
  policy::PolicyBatch batch;
  batch.batch = static_cast<int>(b1 - b0);
  for (size_t i = b0; i < b1; ++i) {
    const ChunkSample& s = *a.samples[order[i]];
    batch.images_u8.insert(batch.images_u8.end(), s.images.begin(), s.images.end());
    batch.tokens.push_back(s.tokens);
    batch.state.insert(batch.state.end(), s.state.begin(), s.state.end());
    batch.pref.insert(batch.pref.end(), s.pref.begin(), s.pref.end());
    policy::PruneConfig p = s.prune;
    if (cfg.update == UpdateMode::kFullTokens) {
      p = policy::PruneConfig{};
    } else if (cfg.update == UpdateMode::kMismatch) {
      p.k = -1;
      p.keep_ratio = s.keep_ratio >= 0.5 ? s.keep_ratio - 0.25 : s.keep_ratio + 0.25;
      p.seed ^= 0x5bd1e995ull;
    }
    batch.prune.push_back(p);
  }
  return batch;
}

// One clipped-surrogate step on the minibatch order[b0, b1): the executed part of each chunk
// gets its log-prob again (mu (B, H*A), shared log_std (H*A)), ratio r = exp(logp - old_logp),
// loss -min(r A, clip(r, 1 - clip_low, 1 + clip_high) A); gradients flow only where the clip
// is inactive. Adds the minibatch's k3 KL, clip fraction and loss to st.
void minibatch_step(policy::Policy& pol, policy::AdamW& opt, const GrpoConfig& cfg, const Advantages& a,
                    const std::vector<size_t>& order, size_t b0, size_t b1, policy::Activations<float>& act,
                    UpdateStats& st) {
  const auto& pc = pol.config();
  const int n_act = pc.chunk * pc.action_dim;
  const int B = static_cast<int>(b1 - b0);
  // Under mpirun the minibatch's parts are dealt to ranks (learn/data_parallel.h): each rank
  // runs forward on its parts, the ranks all-gather the parts' mu, every rank computes every
  // row's loss terms alike, and backward runs on each rank's parts; the gradients are summed in
  // part order, the bits one process computes.
  const bool dealt = ranks::size() > 1;
  const auto ranges = batch_part_ranges(B, act.batch_parts);
  std::vector<policy::Activations<float>> part_act(dealt ? ranges.size() : 0);
  std::vector<policy::PolicyBatch> batches(dealt ? ranges.size() : 1);  // alive until backward
  policy::PolicyOutput<float> out;
  if (!dealt) {
    batches[0] = update_batch(cfg, a, order, b0, b1);
    out = pol.forward(batches[0], act);
  } else {
    std::vector<float> my_mu;
    for (size_t t = 0; t < ranges.size(); ++t) {
      if (!ranks::mine(t)) continue;
      part_act[t].batch_parts = 1;
      batches[t] = update_batch(cfg, a, order, b0 + ranges[t].first, b0 + ranges[t].second);
      auto o = pol.forward(batches[t], part_act[t]);
      my_mu.insert(my_mu.end(), o.mu.begin(), o.mu.end());
      out.log_std = o.log_std;
    }
    const auto got = ranks::all_gather(std::string(reinterpret_cast<const char*>(my_mu.data()), my_mu.size() * sizeof(float)));
    std::vector<size_t> at(got.size(), 0);
    out.mu.resize(static_cast<size_t>(B) * n_act);
    for (size_t t = 0; t < ranges.size(); ++t) {
      const size_t r = t % got.size(), bytes = static_cast<size_t>(ranges[t].second - ranges[t].first) * n_act * sizeof(float);
      if (at[r] + bytes > got[r].size()) throw std::runtime_error("grpo: rank " + std::to_string(r) + " sent too few rows");
      std::memcpy(out.mu.data() + static_cast<size_t>(ranges[t].first) * n_act, got[r].data() + at[r], bytes);
      at[r] += bytes;
    }
    if (out.log_std.empty()) {  // a rank with no part of this minibatch
      const float* ls = pol.params().data() + pol.params().find("head.log_std")->offset;
      out.log_std.assign(ls, ls + n_act);
    }
  }
  policy::OutputGrad<float> g;
  g.d_mu.assign(out.mu.size(), 0.f);  // (B, H*A)
  g.d_log_std.assign(n_act, 0.f);      // (H*A)
  double kl = 0, clipped = 0, loss = 0;
  for (int i = 0; i < B; ++i) {
    const ChunkSample& s = *a.samples[order[b0 + i]];
    const double A = a.sample_adv[order[b0 + i]];
    const int n = s.valid * pc.action_dim;
    const float* mu = out.mu.data() + static_cast<size_t>(i) * n_act;
    double logp = policy::squashed_log_prob<float>(mu, out.log_std.data(), s.u.data(), n);
    double logr = logp - s.old_logp;
    double r = std::exp(std::clamp(logr, -20.0, 20.0));
    kl += (r - 1) - logr;  // k3 estimator of KL(old || new)
    double rc = std::clamp(r, 1 - cfg.clip_low, 1 + cfg.clip_high);
    loss += -std::min(r * A, rc * A);
    bool active = A >= 0 ? r <= 1 + cfg.clip_high : r >= 1 - cfg.clip_low;
    if (!active) clipped += 1;
    if (active) {
      float gl = static_cast<float>(-A * r / B);  // dL/dlogp
      policy::squashed_log_prob_backward<float>(mu, out.log_std.data(), s.u.data(), n, gl,
                                                g.d_mu.data() + static_cast<size_t>(i) * n_act, g.d_log_std.data());
    }
  }
  kl /= B;
  if (st.n_mb == 0) st.kl_first = kl;  // before any update: the pure rollout/update mismatch
  st.kl_sum += kl;
  st.kl_max = std::max(st.kl_max, kl);
  st.clip_sum += clipped / B;
  st.loss_sum += loss / B;
  ++st.n_mb;
  pol.zero_grad();
  if (!dealt) {
    pol.backward(act, g);
  } else {
    std::vector<float> mine;
    for (size_t t = 0; t < ranges.size(); ++t) {
      if (!ranks::mine(t)) continue;
      policy::OutputGrad<float> gt;  // the part's rows; the shared log_std term goes with part 0, as in one process
      gt.d_mu.assign(g.d_mu.begin() + static_cast<long>(ranges[t].first) * n_act,
                     g.d_mu.begin() + static_cast<long>(ranges[t].second) * n_act);
      if (t == 0) gt.d_log_std = g.d_log_std;
      pol.zero_grad();
      pol.backward(part_act[t], gt);
      mine.insert(mine.end(), pol.params().grad(), pol.params().grad() + pol.params().size());
    }
    sum_part_grads(pol, static_cast<int>(ranges.size()), mine);
  }
  policy::clip_grad_norm(pol.params(), cfg.grad_clip);
  opt.step(pol.params(), cfg.lr);
}

// Step 3: `epochs` passes over the samples in minibatches, shuffled anew each pass.
UpdateStats update_policy(policy::Policy& pol, policy::AdamW& opt, const GrpoConfig& cfg, const Advantages& a, long it) {
  UpdateStats st;
  policy::Rng shuffle(mix_seed(cfg.seed ^ 0xABCDEF, it));
  std::vector<size_t> order(a.samples.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  policy::Activations<float> act;
  act.batch_parts = cfg.batch_parts;  // the same parts on any machine, and dealt to ranks under mpirun
  for (int ep = 0; ep < cfg.epochs && !a.samples.empty(); ++ep) {
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[shuffle.next_u64() % i]);
    for (size_t b0 = 0; b0 < order.size(); b0 += cfg.minibatch)
      minibatch_step(pol, opt, cfg, a, order, b0, std::min(order.size(), b0 + cfg.minibatch), act, st);
  }
  return st;
}

// The metrics row of iteration `it` (seconds: its wall time).
nlohmann::json metrics_row(const GrpoConfig& cfg, long it, const Advantages& a, const UpdateStats& u,
                           std::pair<double, double> keep, const std::vector<std::string>& group_tasks,
                           const TaskSampler& sampler, double sec) {
  nlohmann::json row = {{"step", it + 1},
                        {"rollout_success", a.success},
                        {"groups_kept", a.kept_groups},
                        {"samples", a.samples.size()},
                        {"approx_kl", u.n_mb ? u.kl_sum / u.n_mb : 0.0},
                        {"approx_kl_max", u.kl_max},
                        {"approx_kl_first", u.kl_first},
                        {"clip_fraction", u.n_mb ? u.clip_sum / u.n_mb : 0.0},
                        {"loss", u.n_mb ? u.loss_sum / u.n_mb : 0.0},
                        {"keep_lo", keep.first},
                        {"keep_hi", keep.second},
                        {"update", mode_name(cfg.update)},
                        {"tasks", group_tasks},
                        {"seconds", sec}};
  if (cfg.task_sampling == "adaptive") row["task_success"] = sampler.to_json();
  return row;
}

}  // namespace

std::string train_grpo(const GrpoConfig& cfg_in, const std::string& run_dir, bool quiet, long stop_at) {
  GrpoConfig cfg = cfg_in;
  if (cfg.init.empty()) throw std::invalid_argument("grpo: no initial checkpoint (\"init\")");
  if (cfg.tasks.empty()) cfg.tasks = sim::all_task_names();
  auto ck = policy::load_checkpoint(cfg.init);
  policy::Policy pol = ck.make_policy();
  const policy::Tokenizer tok = ck.tokenizer;
  const auto& pc = pol.config();
  if (cfg.init_log_std) {
    const size_t ls = pol.params().find("head.log_std")->offset;
    for (int k = 0; k < pc.act_dim(); ++k) pol.params().data()[ls + k] = static_cast<float>(*cfg.init_log_std);
  }
  policy::AdamWConfig ac;
  ac.weight_decay = 0.0;
  policy::AdamW opt(pol.params(), ac);
  RunState state(run_dir, cfg.to_json());
  long start = state.resume(pol, opt);
  if (start > 0) spdlog::info("grpo: resuming at iteration {}", start);
  TaskSampler sampler(cfg.tasks, cfg.task_sampling == "adaptive", cfg.seed);
  if (start > 0) {
    nlohmann::json last = last_metrics_row(run_dir);
    if (last.is_object() && last.contains("task_success")) sampler.restore(last["task_success"]);
  }
  Progress bar("grpo", cfg.iterations - start, quiet || !ranks::root());
  // Rollouts on worker processes kept for the whole run (each keeps its Envs).
  std::unique_ptr<WorkerPool> pool;
  if (cfg.workers > 1 && worker_processes_enabled()) pool = std::make_unique<WorkerPool>(cfg.workers);

  for (long it = start; it < cfg.iterations; ++it) {
    auto t0 = std::chrono::steady_clock::now();
    auto keep = cfg.keep_range(static_cast<double>(it) / cfg.iterations);
    const std::vector<std::string> group_tasks = sampler.pick(it, cfg.groups_per_iter);
    const Rollouts rollouts = run_rollouts(pol, tok, cfg, keep, make_rollout_jobs(cfg, it, group_tasks), pool.get());
    const auto t1 = std::chrono::steady_clock::now();
    const Advantages adv = group_advantages(cfg, rollouts, group_tasks, sampler);
    const UpdateStats upd = update_policy(pol, opt, cfg, adv, it);
    const auto t2 = std::chrono::steady_clock::now();
    double sec = std::chrono::duration<double>(t2 - t0).count();
    nlohmann::json row = metrics_row(cfg, it, adv, upd, keep, group_tasks, sampler, sec);
    // where the iteration's time went: rollouts (with their sharing between ranks) and update
    row["rollout_seconds"] = std::chrono::duration<double>(t1 - t0).count();
    row["update_seconds"] = std::chrono::duration<double>(t2 - t1).count();
    if (ranks::size() > 1) {
      row["share_seconds"] = rollouts.share_seconds;
      row["share_bytes_received"] = rollouts.share_bytes;
    }
    state.log(row);
    spdlog::debug("grpo {}", row.dump());
    bar.tick(1, "success " + std::to_string(adv.success).substr(0, 4) + " kl " +
                    std::to_string(upd.n_mb ? upd.kl_sum / upd.n_mb : 0.0).substr(0, 7));
    // every rank summed the same part gradients: a rank whose weights differ stops the run
    if (ranks::size() > 1)
      ranks::same_everywhere(crc32_of(pol.params().data(), pol.params().size() * sizeof(float)),
                             "grpo: the weights after iteration " + std::to_string(it + 1));
    state.save(pol, opt, tok, it + 1);
    if (ranks::root() && cfg.snapshot_every > 0 && (it + 1) % cfg.snapshot_every == 0 && it + 1 < cfg.iterations) {
      nlohmann::json snap = {{"name", "sieve-policy"}, {"stage", "grpo"}, {"init", cfg.init},
                             {"iteration", it + 1}, {"config", cfg.to_json()}};
      policy::save_checkpoint(run_dir + "/iter_" + std::to_string(it + 1) + ".ckpt", pol, tok, snap.dump());
    }
    if (stop_at > 0 && it + 1 == stop_at && it + 1 < cfg.iterations) {
      bar.finish();
      throw TrainingStopped("stopped at iteration " + std::to_string(stop_at) + "; run again to resume");
    }
  }
  bar.finish();
  nlohmann::json manifest = {{"name", "sieve-policy"}, {"stage", "grpo"}, {"init", cfg.init}, {"config", cfg.to_json()}};
  std::string final_path = run_dir + "/final.ckpt";
  if (ranks::root()) policy::save_checkpoint(final_path, pol, tok, manifest.dump());
  return final_path;
}

}  // namespace sieve::learn
