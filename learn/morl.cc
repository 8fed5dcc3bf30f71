// Multi-objective stage II: the replay buffer, episode collection and the twin-critic learner.
#include "learn/morl.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <deque>
#include <filesystem>
#include <mutex>
#include <thread>

#include "common/binio.h"
#include "common/files.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "common/worker_pool.h"
#include "eval/controller.h"
#include "eval/episode_workers.h"
#include "eval/eval.h"
#include "eval/grid_spec.h"
#include "eval/threads.h"
#include "learn/bc.h"
#include "learn/config.h"
#include "learn/linear_support.h"
#include "learn/run_state.h"
#include "policy/checkpoint.h"
#include "policy/critic.h"
#include "policy/distribution.h"
#include "policy/optim.h"
#include "sim/env.h"
#include "sim/task.h"

namespace sieve::learn {
namespace {

using eval::mix_seed;
using eval::observation_to_batch;
using eval::parse_preference_item;
using eval::run_workers;
using eval::SingleThreadOmp;
using policy::Policy;
using policy::VectorCritic;

constexpr int K = sim::kNumObjectives;

// Replay buffer of decision steps: backbone features before and after, the executed part of
// the sampled chunk, the summed vector reward over the executed steps, the episode's
// preference and whether the step ended the episode in success (a true terminal; the horizon
// is a truncation and bootstraps).
struct Replay {
  int zd = 0, ad = 0;
  long cap = 0, size = 0, head = 0;
  std::vector<float> z, z2, a, r, w, done, g;
  // The range of the Monte-Carlo returns pushed so far, per objective (clip_targets).
  std::array<float, K> g_lo{}, g_hi{};
  Replay(int zd_, int ad_, long cap_) : zd(zd_), ad(ad_), cap(cap_) {
    z.resize(cap * zd);
    z2.resize(cap * zd);
    a.resize(cap * ad);
    r.resize(cap * K);
    w.resize(cap * K);
    done.resize(cap);
    g.resize(cap * K);
  }
  struct Item {
    std::vector<float> z, z2, a;
    std::array<float, K> r{}, w{};
    bool done = false;
    std::array<float, K> g{};  // discounted return from this decision to the episode's end
  };
  void push(const Item& it) {
    long i = head;
    std::copy(it.z.begin(), it.z.end(), z.begin() + i * zd);
    std::copy(it.z2.begin(), it.z2.end(), z2.begin() + i * zd);
    std::copy(it.a.begin(), it.a.end(), a.begin() + i * ad);
    for (int k = 0; k < K; ++k) {
      r[i * K + k] = it.r[k];
      w[i * K + k] = it.w[k];
      g[i * K + k] = it.g[k];
      g_lo[k] = size == 0 ? it.g[k] : std::min(g_lo[k], it.g[k]);
      g_hi[k] = size == 0 ? it.g[k] : std::max(g_hi[k], it.g[k]);
    }
    done[i] = it.done ? 1.f : 0.f;
    head = (head + 1) % cap;
    size = std::min(size + 1, cap);
  }
};

struct Batch {
  int B = 0;
  std::vector<float> z, z2, a, r, w, done, g;
  std::vector<float> w_data;  // when w is relabelled: the preference each transition's episode ran with
};

Batch sample(const Replay& rb, int B, policy::Rng& rng) {
  Batch b;
  b.B = B;
  b.z.resize(B * rb.zd);
  b.z2.resize(B * rb.zd);
  b.a.resize(B * rb.ad);
  b.r.resize(B * K);
  b.w.resize(B * K);
  b.g.resize(B * K);
  b.done.resize(B);
  for (int i = 0; i < B; ++i) {
    long j = static_cast<long>(rng.next_u64() % static_cast<uint64_t>(rb.size));
    std::copy_n(rb.z.begin() + j * rb.zd, rb.zd, b.z.begin() + i * rb.zd);
    std::copy_n(rb.z2.begin() + j * rb.zd, rb.zd, b.z2.begin() + i * rb.zd);
    std::copy_n(rb.a.begin() + j * rb.ad, rb.ad, b.a.begin() + i * rb.ad);
    for (int k = 0; k < K; ++k) {
      b.r[i * K + k] = rb.r[j * K + k];
      b.w[i * K + k] = rb.w[j * K + k];
      b.g[i * K + k] = rb.g[j * K + k];
    }
    b.done[i] = rb.done[j];
  }
  return b;
}

struct EpisodeJob {
  std::string task;
  uint64_t seed;
  float w_eff;
  std::vector<float> gain_shift;  // es: the shift of the gain's pre-tanh output per action axis (empty: none)
};

struct EpisodeOut {
  std::vector<Replay::Item> items;
  bool success = false;
  std::array<double, K> returns{};
  std::vector<int32_t> tokens;  // the episode's instruction (the training distribution draws one per seed)
};

// One stochastic episode with the current head; records a replay item per decision.
EpisodeOut run_episode(const Policy& pol, const policy::Tokenizer& tok, sim::Env& env, const EpisodeJob& job,
                       const MorlConfig& cfg, policy::Activations<float>& act, policy::Rng& rng) {
  const auto& pc = pol.config();
  const int A = pc.action_dim, HA = pc.act_dim(), n = cfg.exec_steps * A;
  EpisodeOut out;
  env.reset(job.seed, -1);
  auto tokens = tok.encode(env.instruction(), pc.max_instr_len);
  out.tokens = tokens;
  std::array<float, 2> w{job.w_eff, 1.0f - job.w_eff};
  policy::PruneConfig prune;
  prune.keep_ratio = cfg.keep_ratio;
  policy::PolicyBatch batch;
  std::deque<sim::Action> queue;
  bool have = false;
  Replay::Item cur;
  auto features = [&](const sim::Observation& o) {
    observation_to_batch(o, tokens, w, prune, batch);
    return pol.forward(batch, act);
  };
  while (!env.done()) {
    if (queue.empty()) {
      auto f = features(env.observe_images());
      if (have) {
        cur.z2 = f.z;
        out.items.push_back(std::move(cur));
        cur = Replay::Item{};
      }
      std::vector<float> u(HA), a(HA);
      policy::squashed_sample<float>(f.mu.data(), f.log_std.data(), HA, rng, u.data(), a.data());
      cur.z = f.z;
      cur.a.assign(a.begin(), a.begin() + n);
      cur.w = w;
      cur.r = {0, 0};
      have = true;
      for (int h = 0; h < cfg.exec_steps; ++h) {
        sim::Action s{};
        for (int k = 0; k < A && k < 4; ++k) s[k] = a[h * A + k];
        queue.push_back(s);
      }
    }
    sim::Action s = queue.front();
    queue.pop_front();
    auto r = env.step(s);
    for (int k = 0; k < K; ++k) {
      cur.r[k] += static_cast<float>(r.vec_reward[k]);
      out.returns[k] += r.vec_reward[k];
    }
  }
  out.success = env.succeeded();
  if (have) {
    cur.done = out.success;
    cur.z2 = out.success ? cur.z : features(env.observe_images()).z;
    out.items.push_back(std::move(cur));
  }
  return out;
}

constexpr char kMorlJobMagic[9] = "SIEVEMRJ";
constexpr char kMorlOutMagic[9] = "SIEVEMRO";

// An Env of the training distribution for `task`, made once per task.
sim::Env& training_env(std::map<std::string, std::unique_ptr<sim::Env>>& envs, const std::string& task, int image_size) {
  auto& env = envs[task];
  if (!env) {
    sim::EnvConfig ec;
    ec.image_size = image_size;
    ec.train_randomize = true;
    ec.lazy_images = true;
    env = std::make_unique<sim::Env>(task, ec);
  }
  return *env;
}

// pol with its gain branch's pre-tanh output shifted by shift[a] on action axis a of every
// chunk step: the last layer's bias moves, which shifts that output for every preference alike.
Policy shifted_gain(const Policy& pol, const std::vector<float>& shift) {
  const auto& pc = pol.config();
  if (!pc.residual_gain || static_cast<int>(shift.size()) != pc.action_dim)
    throw std::invalid_argument("morl: a gain shift needs a preference-only gain and one value per action axis");
  Policy p = pol;
  const policy::ParamSlice* b = p.params().find("head.res1.b");
  if (!b) throw std::logic_error("morl: the gain branch has no head.res1.b");
  for (int k = 0; k < pc.act_dim(); ++k) p.params().data()[b->offset + k] += shift[k % pc.action_dim];
  return p;
}

// One collection episode, as the calling thread or a worker process runs it. Its action noise
// depends on the seed alone, so the two episodes of an antithetic pair share it.
EpisodeOut collect_episode(const Policy& pol, const policy::Tokenizer& tok, sim::Env& env, const EpisodeJob& job,
                           const MorlConfig& cfg, policy::Activations<float>& act) {
  policy::Rng rng(mix_seed(job.seed, 17));
  if (!job.gain_shift.empty()) return run_episode(shifted_gain(pol, job.gain_shift), tok, env, job, cfg, act, rng);
  return run_episode(pol, tok, env, job, cfg, act, rng);
}

// A collection job's request after the policy file's path.
void put_collect_job(BinaryWriter& w, const EpisodeJob& job, const MorlConfig& cfg) {
  w.put_string(job.task);
  w.put<uint64_t>(job.seed);
  w.put<float>(job.w_eff);
  w.put_vector(job.gain_shift);
  w.put<double>(cfg.keep_ratio);
  w.put<int32_t>(cfg.exec_steps);
}

// One collection episode's outcome and replay items, into a container.
void put_collected(BinaryWriter& w, const EpisodeOut& o) {
  w.put<uint8_t>(o.success ? 1 : 0);
  w.put(o.returns);
  w.put_vector(o.tokens);
  w.put<uint64_t>(o.items.size());
  for (const auto& it : o.items) {
    w.put_vector(it.z);
    w.put_vector(it.z2);
    w.put_vector(it.a);
    w.put(it.r);
    w.put(it.w);
    w.put<uint8_t>(it.done ? 1 : 0);
  }
}

// The worker's side of a collection episode: success, returns, then every replay item.
void serve_collect(const eval::WorkerPolicy& wp, BinaryReader& r, BinaryWriter& w) {
  static std::map<std::string, std::unique_ptr<sim::Env>> envs;
  static policy::Activations<float> act;
  EpisodeJob job;
  job.task = r.get_string();
  job.seed = r.get<uint64_t>();
  job.w_eff = r.get<float>();
  job.gain_shift = r.get_vector<float>();
  MorlConfig cfg;
  cfg.keep_ratio = r.get<double>();
  cfg.exec_steps = r.get<int32_t>();
  sim::Env& env = training_env(envs, job.task, wp.pol->config().image_size);
  put_collected(w, collect_episode(*wp.pol, wp.ck->tokenizer, env, job, cfg, act));
}

const PoolJobKind collect_kind("morl_collect", kMorlJobMagic, kMorlOutMagic, 2, eval::on_worker_policy(serve_collect));

// put_collected's counterpart.
EpisodeOut get_collected(BinaryReader& r) {
  EpisodeOut o;
  o.success = r.get<uint8_t>() != 0;
  o.returns = r.get<std::array<double, K>>();
  o.tokens = r.get_vector<int32_t>();
  const uint64_t n = r.get<uint64_t>();
  if (n > r.remaining()) r.fail("more items than bytes");
  o.items.resize(n);
  for (auto& it : o.items) {
    it.z = r.get_vector<float>();
    it.z2 = r.get_vector<float>();
    it.a = r.get_vector<float>();
    it.r = r.get<std::array<float, K>>();
    it.w = r.get<std::array<float, K>>();
    it.done = r.get<uint8_t>() != 0;
  }
  return o;
}

}  // namespace

MorlConfig MorlConfig::from_json(const nlohmann::json& j) {
  check_keys(j, {"stage", "init", "tasks", "variant", "head", "fresh_head", "actor", "residual_hidden", "residual_scale", "residual_gain",
                 "residual_raw_w", "residual_task", "residual_task_offset", "residual_task_slope", "residual_linear", "relabel", "mc_updates", "clip_targets", "bootstrap_gate", "actor_loss", "awr_beta", "awr_clip", "es_sigma", "es_success", "es_axes", "es_relabel", "es_relabel_radius", "es_relabel_radius_end", "es_shuffle", "es_norm_bins", "es_pairs_by_spread", "weights", "bc_reg", "warmup", "iterations",
                 "episodes_per_iter",
                 "updates_per_iter", "batch", "gamma", "tau", "alpha", "lr_actor", "lr_actor_end", "lr_critic", "warmup_updates",
                 "warmup_actor_every", "policy_delay", "bc_start", "bc_end", "keep_ratio", "init_log_std", "exec_steps", "buffer",
                 "critic_hidden", "critics", "workers", "eval_episodes", "seed"},
             "morl config");
  MorlConfig c;
  try {
#define GET(k) read_key(j, #k, c.k)
    GET(init); GET(tasks); GET(variant); GET(head); GET(fresh_head); GET(weights); GET(bc_reg); GET(warmup); GET(iterations);
    GET(episodes_per_iter); GET(updates_per_iter); GET(batch); GET(gamma); GET(tau); GET(alpha);
    GET(lr_actor); GET(lr_actor_end); GET(lr_critic); GET(warmup_updates); GET(warmup_actor_every); GET(policy_delay);
    GET(bc_start); GET(bc_end); GET(keep_ratio); GET(init_log_std); GET(exec_steps); GET(buffer); GET(critic_hidden); GET(critics);
    GET(workers); GET(eval_episodes); GET(seed);
    GET(actor); GET(residual_hidden); GET(residual_scale); GET(residual_gain); GET(residual_raw_w); GET(residual_task); GET(residual_task_offset); GET(residual_task_slope); GET(residual_linear); GET(relabel); GET(mc_updates); GET(clip_targets);
    GET(bootstrap_gate); GET(actor_loss); GET(awr_beta); GET(awr_clip); GET(es_sigma); GET(es_success); GET(es_axes); GET(es_relabel); GET(es_relabel_radius); GET(es_relabel_radius_end); GET(es_shuffle); GET(es_norm_bins); GET(es_pairs_by_spread);
#undef GET
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("morl config: ") + e.what());
  }
  if (c.variant != "capql" && c.variant != "gpi") throw std::invalid_argument("morl config: variant must be capql or gpi");
  if (c.head != "film" && c.head != "concat") throw std::invalid_argument("morl config: head must be film or concat");
  if (c.weights != "auto" && c.weights != "uniform" && c.weights != "linear_support" && c.weights != "efficiency" &&
      c.weights != "safety")
    throw std::invalid_argument("morl config: weights must be auto, uniform, linear_support, efficiency or safety");
  if (c.iterations < 1 || c.episodes_per_iter < 1 || c.updates_per_iter < 0 || c.batch < 1)
    throw std::invalid_argument("morl config: iterations, episodes_per_iter, batch >= 1, updates_per_iter >= 0");
  if (!(c.gamma > 0 && c.gamma < 1) || !(c.tau > 0 && c.tau <= 1) || c.alpha < 0)
    throw std::invalid_argument("morl config: need 0 < gamma < 1, 0 < tau <= 1, alpha >= 0");
  if (!(c.lr_actor_end == -1 || (c.lr_actor_end >= 0 && c.lr_actor_end <= c.lr_actor)))
    throw std::invalid_argument("morl config: lr_actor_end must be -1 (a constant rate) or lie in [0, lr_actor]");
  if (!(c.es_relabel_radius_end == -1 ||
        (c.actor_loss == "es" && c.es_relabel_radius > 0 && c.es_relabel_radius_end > 0 && c.es_relabel_radius_end <= c.es_relabel_radius)))
    throw std::invalid_argument(
        "morl config: es_relabel_radius_end must be -1 (a constant radius) or, with actor_loss es and es_relabel_radius > 0, lie in "
        "(0, es_relabel_radius]");
  if (!(c.keep_ratio > 0 && c.keep_ratio <= 1)) throw std::invalid_argument("morl config: keep_ratio must lie in (0, 1]");
  if (c.buffer < c.batch || c.policy_delay < 1 || c.warmup_actor_every < 1)
    throw std::invalid_argument("morl config: buffer >= batch, policy_delay >= 1, warmup_actor_every >= 1");
  if (c.actor != "head" && c.actor != "residual") throw std::invalid_argument("morl config: actor must be head or residual");
  if (c.actor == "residual" && (c.fresh_head || c.head != "film"))
    throw std::invalid_argument("morl config: a residual actor keeps the stage-I FiLM head (no fresh_head, no concat)");
  if (c.residual_hidden < 1 || !(c.residual_scale > 0 && c.residual_scale <= 10))
    throw std::invalid_argument("morl config: residual_hidden >= 1 and residual_scale in (0, 10]");
  if (c.actor_loss != "q" && c.actor_loss != "awr" && c.actor_loss != "es")
    throw std::invalid_argument("morl config: actor_loss must be q, awr or es");
  if (c.actor_loss == "es" && (c.actor != "residual" || !c.residual_gain || c.episodes_per_iter % 2 != 0 || !(c.es_sigma > 0) ||
                                !(c.es_success >= 0) || c.es_axes < 1 || c.es_relabel < 1 || c.es_relabel > 64 ||
                                !(c.es_relabel_radius >= 0 && c.es_relabel_radius <= 1)))
    throw std::invalid_argument(
        "morl config: actor_loss es needs actor residual with residual_gain, an even episodes_per_iter, es_sigma > 0, es_success >= 0, "
        "es_axes >= 1, es_relabel in [1, 64] and es_relabel_radius in [0, 1]");
  if ((c.residual_task || c.residual_task_offset || c.residual_task_slope) && (c.actor != "residual" || c.actor_loss != "es"))
    throw std::invalid_argument(
        "morl config: residual_task, residual_task_offset and residual_task_slope need actor residual with actor_loss es (the "
        "replay buffer keeps no instructions)");
  if (c.residual_linear && (c.actor_loss != "es" || c.residual_task))
    throw std::invalid_argument(
        "morl config: residual_linear needs actor_loss es (a gain) and reads the task through residual_task_offset and "
        "residual_task_slope, not residual_task");
  if (c.es_shuffle && c.actor_loss != "es") throw std::invalid_argument("morl config: es_shuffle needs actor_loss es");
  if (c.es_norm_bins != 0 && (c.actor_loss != "es" || c.es_norm_bins < 1 || c.es_norm_bins > 64))
    throw std::invalid_argument("morl config: es_norm_bins needs actor_loss es and lies in [1, 64] (0: one rms for all rows)");
  if (c.es_pairs_by_spread && (c.actor_loss != "es" || !c.es_shuffle))
    throw std::invalid_argument(
        "morl config: es_pairs_by_spread needs actor_loss es with es_shuffle (else a task's pairs take neighbouring strata)");
  if (!(c.awr_beta > 0) || !(c.awr_clip >= 1)) throw std::invalid_argument("morl config: awr_beta > 0 and awr_clip >= 1");
  if (c.critics < 2 || c.critics > 16) throw std::invalid_argument("morl config: critics must lie in [2, 16]");
  if (!(c.relabel >= 0 && c.relabel <= 1) || c.mc_updates < 0)
    throw std::invalid_argument("morl config: relabel must lie in [0, 1] and mc_updates be >= 0");
  for (const auto& t : c.tasks) sim::resolve_tasks(t);
  return c;
}

std::vector<double> es_row_scales(const std::vector<float>& w, const std::vector<double>& d, int bins) {
  if (w.size() != d.size() || bins < 0) throw std::invalid_argument("es_row_scales: one weight per row and bins >= 0");
  const int n = std::max(1, bins);
  auto bin = [n](float we) { return std::clamp(static_cast<int>(we * n), 0, n - 1); };
  std::vector<double> ms(n, 0.0);
  std::vector<int> count(n, 0);
  for (size_t i = 0; i < d.size(); ++i) {
    ms[bin(w[i])] += d[i] * d[i];
    ++count[bin(w[i])];
  }
  std::vector<double> out(d.size());
  for (size_t i = 0; i < d.size(); ++i) {
    const int b = bin(w[i]);
    out[i] = std::sqrt(ms[b] / count[b]);
  }
  return out;
}

std::vector<int> es_task_pairs(const std::vector<double>& spread, int P) {
  const int T = static_cast<int>(spread.size());
  if (T < 1 || P < T) throw std::invalid_argument("es_task_pairs: at least one task and a pair for each");
  double widest = 0;
  for (double v : spread) widest = std::max(widest, v);
  std::vector<double> s(T);
  for (int t = 0; t < T; ++t) s[t] = widest > 0 ? (spread[t] > 0 ? spread[t] : widest) : 1.0;
  // one pair each, then the rest in proportion to s by largest remainders (ties to the lower task)
  double sum = 0;
  for (double v : s) sum += v;
  const int rest = P - T;
  std::vector<int> n(T, 1);
  std::vector<std::pair<double, int>> rem(T);
  int dealt = 0;
  for (int t = 0; t < T; ++t) {
    const double q = rest * s[t] / sum;
    n[t] += static_cast<int>(q);
    dealt += static_cast<int>(q);
    rem[t] = {q - static_cast<int>(q), t};
  }
  std::stable_sort(rem.begin(), rem.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  for (int k = 0; k < rest - dealt; ++k) ++n[rem[k].second];
  return n;
}

float es_relabel_weight(float w, int m, int M, double r) {
  if (m == 0) return w;
  if (r <= 0) {
    const float we = w + static_cast<float>(m) / M;
    return we > 1.0f ? we - 1.0f : we;
  }
  const int j = (m + 1) / 2;  // 1, 1, 2, 2, ...: +r j / J, then -r j / J
  const double x = w + (m % 2 ? 1.0 : -1.0) * r * j / std::max(1, M / 2);
  return static_cast<float>(x < 0 ? -x : (x > 1 ? 2 - x : x));  // r <= 1 keeps one reflection enough
}

std::vector<int> es_strata(uint64_t seed, long it, int P, bool shuffle) {
  std::vector<int> order(P);
  for (int i = 0; i < P; ++i) order[i] = i;
  if (!shuffle) return order;
  policy::Rng r(mix_seed(mix_seed(seed, 0x5712A7Aull), static_cast<uint64_t>(it)));  // apart from the pairs' own seeds
  for (int i = P; i > 1; --i) std::swap(order[i - 1], order[r.next_u64() % i]);
  return order;
}

nlohmann::json MorlConfig::to_json() const {
  nlohmann::json j = {{"stage", "morl"}, {"init", init}, {"tasks", tasks}, {"variant", variant}, {"head", head}, {"weights", weights},
          {"bc_reg", bc_reg}, {"warmup", warmup}, {"iterations", iterations},
          {"episodes_per_iter", episodes_per_iter}, {"updates_per_iter", updates_per_iter}, {"batch", batch},
          {"gamma", gamma}, {"tau", tau}, {"alpha", alpha}, {"lr_actor", lr_actor}, {"lr_critic", lr_critic},
          {"warmup_updates", warmup_updates}, {"warmup_actor_every", warmup_actor_every},
          {"policy_delay", policy_delay}, {"bc_start", bc_start}, {"bc_end", bc_end}, {"keep_ratio", keep_ratio}, {"init_log_std", init_log_std},
          {"exec_steps", exec_steps}, {"buffer", buffer}, {"critic_hidden", critic_hidden}, {"workers", workers},
          {"eval_episodes", eval_episodes}, {"seed", seed}};
  if (fresh_head) j["fresh_head"] = true;  // only when set, so that older run folders still resume
  if (actor != "head") {                   // likewise the remedies, each only away from its default
    j["actor"] = actor;
    j["residual_hidden"] = residual_hidden;
    j["residual_scale"] = residual_scale;
    if (residual_gain) j["residual_gain"] = true;
    if (residual_raw_w) j["residual_raw_w"] = true;
    if (residual_task) j["residual_task"] = true;
    if (residual_task_offset) j["residual_task_offset"] = true;
    if (residual_task_slope) j["residual_task_slope"] = true;
    if (residual_linear) j["residual_linear"] = true;
  }
  if (critics != 2) j["critics"] = critics;
  if (lr_actor_end >= 0) j["lr_actor_end"] = lr_actor_end;
  if (relabel > 0) j["relabel"] = relabel;
  if (mc_updates > 0) j["mc_updates"] = mc_updates;
  if (clip_targets) j["clip_targets"] = true;
  if (bootstrap_gate) j["bootstrap_gate"] = true;
  if (actor_loss != "q") {
    j["actor_loss"] = actor_loss;
    j["awr_beta"] = awr_beta;
    j["awr_clip"] = awr_clip;
  }
  if (actor_loss == "es") {
    j["es_sigma"] = es_sigma;
    if (es_success > 0) j["es_success"] = es_success;
    if (es_axes != 4) j["es_axes"] = es_axes;
    if (es_relabel != 1) j["es_relabel"] = es_relabel;
    if (es_relabel_radius > 0) j["es_relabel_radius"] = es_relabel_radius;
    if (es_relabel_radius_end > 0) j["es_relabel_radius_end"] = es_relabel_radius_end;
    if (es_shuffle) j["es_shuffle"] = true;
    if (es_norm_bins != 0) j["es_norm_bins"] = es_norm_bins;
    if (es_pairs_by_spread) j["es_pairs_by_spread"] = true;
  }
  return j;
}

namespace {

// The tasks a run trains on: its "tasks" resolved, or every task.
std::vector<std::string> resolve_run_tasks(const MorlConfig& cfg) {
  if (cfg.init.empty()) throw std::invalid_argument("morl: no stage-I checkpoint (\"init\")");
  std::vector<std::string> tasks;
  for (const auto& t : cfg.tasks.empty() ? std::vector<std::string>{"all"} : cfg.tasks)
    for (auto& n : sim::resolve_tasks(t)) tasks.push_back(n);
  return tasks;
}

// The stage-I policy's config with the run's head kind (exec_steps must fit in one chunk).
policy::PolicyConfig head_config(const MorlConfig& cfg, const Policy& prior) {
  policy::PolicyConfig pc = prior.config();
  if (cfg.exec_steps < 1 || cfg.exec_steps > pc.chunk)
    throw std::invalid_argument("morl: exec_steps must be 1.." + std::to_string(pc.chunk));
  pc.head = cfg.head == "concat" ? policy::HeadKind::kConcat : policy::HeadKind::kFilm;
  if (cfg.actor == "residual") {
    if (prior.config().residual_hidden > 0 && prior.config().residual_hidden != cfg.residual_hidden)
      throw std::invalid_argument("morl: the stage-I checkpoint's residual branch is " +
                                  std::to_string(prior.config().residual_hidden) + " wide, the config's " +
                                  std::to_string(cfg.residual_hidden));
    pc.residual_hidden = cfg.residual_hidden;
    pc.residual_scale = cfg.residual_scale;
    pc.residual_gain = cfg.residual_gain;
    pc.residual_raw_w = cfg.residual_raw_w;
    pc.residual_task = cfg.residual_task;
    pc.residual_task_offset = cfg.residual_task_offset;
    pc.residual_task_slope = cfg.residual_task_slope;
    pc.residual_linear = cfg.residual_linear;
  }
  return pc;
}

// The policy that trains (config pc): the stage-I weights, all of them, or every one but the
// head's (log_std aside) when the head starts fresh (another kind, or fresh_head).
Policy make_head_policy(const MorlConfig& cfg, const Policy& prior, const policy::PolicyConfig& pc) {
  Policy pol(pc, cfg.seed);
  if (pc == prior.config() && !cfg.fresh_head) {
    pol.params().copy_values_from(prior.params());
    return pol;
  }
  const auto none = [](const std::string&) { return false; };
  if (cfg.actor == "residual") {  // every stage-I weight; the new branch keeps its zero-output start
    pol.params().copy_named_from(
        prior.params(), none, [](const std::string& n) { return n.rfind(Policy::kResidualPrefix, 0) == 0; },
        "morl: stage-I checkpoint");
    return pol;
  }
  pol.params().copy_named_from(
      prior.params(), [](const std::string& n) { return n.rfind(Policy::kHeadPrefix, 0) == 0 && n != "head.log_std"; },
      none, "morl: stage-I checkpoint");
  return pol;
}

// The critics' shape: backbone features z (z_dim), the executed actions (exec_steps *
// action_dim) and the preference (K) in, one value per objective (K) out.
policy::CriticConfig critic_config(const MorlConfig& cfg, const policy::PolicyConfig& pc) {
  policy::CriticConfig cc;
  cc.z_dim = pc.z_dim();
  cc.act_dim = cfg.exec_steps * pc.action_dim;
  cc.pref_dim = K;
  cc.hidden = cfg.critic_hidden;
  return cc;
}

// Checkpoint group of critic i ('q') or of its target ('t'): q1, q2, ..., t1, t2, ...
std::string critic_name(char kind, size_t i) { return kind + std::to_string(i + 1); }

// AdamW without weight decay, for the head and every critic.
policy::AdamWConfig no_weight_decay() {
  policy::AdamWConfig ac;
  ac.weight_decay = 0.0;
  return ac;
}

// What one iteration's episodes gave: mean success, mean return per objective, the number of
// weights they were dealt over (0 without linear support).
struct Collected {
  double success = 0;
  std::array<double, K> returns{};
  size_t train_weights = 0;
  double es_spread = 0;  // es: the root mean square of the pairs' scalarised return differences
  double es_success_pairs = 0;  // es: the share of pairs whose two episodes differ in success
};

// Running sums of one iteration's losses, for its metrics row.
struct UpdateStats {
  double critic_loss = 0, actor_loss = 0, bc_loss = 0, q_mean = 0;
  int critic_updates = 0, actor_updates = 0;
};

// Buffers that the updates of one iteration share: head caches (B, HA) of the trained and the
// prior head, critic caches (B, K), and one sample's pre-tanh action (n).
struct UpdateScratch {
  policy::HeadCache<float> hc, hp;
  std::vector<policy::CriticCache<float>> c, ct;  // one per critic, per target critic
  std::vector<float> uu;
};

// One stage-II run: the frozen stage-I policy, the head that learns, the critics (two, or an
// ensemble) with their targets and optimisers, the replay buffer and the preference schedule.
class MorlTrainer {
 public:
  // Loads the stage-I policy, builds head, critics and optimisers, and resumes from last.ckpt.
  MorlTrainer(const MorlConfig& cfg, const std::string& run_dir, bool quiet);
  // Runs the iterations left (throws TrainingStopped after stop_at), evaluates, writes final.ckpt.
  std::string train(long stop_at);

 private:
  void resume();
  void save(long it);
  std::vector<EpisodeJob> make_jobs(long it, std::vector<Vec2>& support_set, std::vector<size_t>& deal);
  Collected collect(long it);
  UpdateStats update();
  void critic_step(const Batch& b, UpdateScratch& s, UpdateStats& st);
  void next_value(const Policy& h, const Batch& b, UpdateScratch& s, std::vector<float>& v, std::vector<float>& logp);
  void actor_step(const Batch& b, UpdateScratch& s, UpdateStats& st);
  void awr_step(const Batch& b, UpdateScratch& s, UpdateStats& st, double beta);
  double es_step(const std::vector<EpisodeJob>& jobs, const std::vector<EpisodeOut>& outs);
  policy::HeadCache<float> gain_forward(const std::vector<float>& w, const std::vector<float>& bags) const;
  nlohmann::json gains() const;
  double annealed(double start, double end) const;
  double actor_lr() const { return annealed(cfg_.lr_actor, cfg_.lr_actor_end); }
  double relabel_radius() const { return annealed(cfg_.es_relabel_radius, cfg_.es_relabel_radius_end); }
  double bc_term(const Batch& b, const float* w, UpdateScratch& s, double beta, std::vector<float>& dmean) const;
  nlohmann::json evaluate();

  const MorlConfig cfg_;
  const bool es_;  // actor_loss "es": antithetic episode pairs move the gain, no critic trains
  const std::string run_dir_;
  const bool quiet_;
  const std::vector<std::string> tasks_;
  const policy::Checkpoint init_;
  const Policy prior_;  // frozen stage-I policy: backbone features, BC target head
  const policy::Tokenizer tok_;
  const policy::PolicyConfig pc_;
  Policy pol_;
  const int zd_, HA_, n_;  // feature width, whole chunk's action width, executed part's width
  const char* const train_prefix_;  // the parameters the actor step moves: the head, or its residual branch
  std::vector<VectorCritic> q_, t_;  // critics and their targets (cfg.critics of each)
  policy::AdamW opt_;
  long it_ = 0;  // the iteration being run, for the actor's rate
  std::vector<policy::AdamW> oq_;  // one per critic
  RunState state_;
  long start_ = 0, updates_ = 0;
  // Preferences: the GPI-LS outer loop, or uniform.
  const bool use_ls_;
  // Single-objective baselines train at one weight only: w_eff = 1 (efficiency) or 0 (safety).
  const double single_w_;
  const std::string ls_path_;
  LinearSupport lsup_;
  Replay rb_;
  size_t ls_ = 0;  // offset of head.log_std (HA) in the policy's parameters
  long total_updates_ = 0;
  // es_pairs_by_spread: per task, a running mean of its rows' squared scaled differences (0: unseen)
  std::vector<double> task_ms_;
  std::vector<int> task_pairs_;  // ... and this iteration's deal: the pairs each task got
  static constexpr double kTaskSpreadRate = 0.1;  // the running spread's weight on each new iteration
  std::vector<std::vector<float>> gain_bags_;  // a branch that reads the task: the last es step's distinct instruction bags
  policy::Rng urng_{0};
  // Collection on worker processes kept for the whole run (each keeps its Envs); none with
  // one worker or without worker processes.
  std::unique_ptr<WorkerPool> pool_;
};

MorlTrainer::MorlTrainer(const MorlConfig& cfg, const std::string& run_dir, bool quiet)
    : cfg_(cfg),
      es_(cfg.actor_loss == "es"),
      run_dir_(run_dir),
      quiet_(quiet),
      tasks_(resolve_run_tasks(cfg)),
      init_(policy::load_checkpoint(cfg.init)),
      prior_(init_.make_policy()),
      tok_(init_.tokenizer),
      pc_(head_config(cfg, prior_)),
      pol_(make_head_policy(cfg, prior_, pc_)),
      zd_(pc_.z_dim()),
      HA_(pc_.act_dim()),
      n_(cfg.exec_steps * pc_.action_dim),
      train_prefix_(cfg.actor == "residual" ? Policy::kResidualPrefix : Policy::kHeadPrefix),
      opt_(pol_.params(), no_weight_decay()),
      state_(run_dir, cfg.to_json()),
      use_ls_(!es_ && (cfg.weights == "linear_support" || (cfg.weights == "auto" && cfg.variant == "gpi"))),
      single_w_(cfg.weights == "efficiency" ? 1.0 : cfg.weights == "safety" ? 0.0 : -1.0),
      ls_path_(run_dir + "/linear_support.json"),
      rb_(zd_, n_, cfg.buffer) {
  // critic i starts from its own seed (the twins' seeds 1 and 2 as before); its target is a copy
  for (int i = 0; i < cfg.critics; ++i) {
    q_.emplace_back(critic_config(cfg, pc_), mix_seed(cfg.seed, i < 2 ? 1 + i : 1000000 + i));
    t_.emplace_back(critic_config(cfg, pc_), 1);
    t_.back().params().copy_values_from(q_.back().params());
    oq_.emplace_back(q_.back().params(), no_weight_decay());
  }
  if (cfg.es_pairs_by_spread) {
    if (static_cast<int>(tasks_.size()) > cfg.episodes_per_iter / 2)
      throw std::invalid_argument("morl config: es_pairs_by_spread needs a pair per task in every iteration (episodes_per_iter >= 2 x tasks)");
    task_ms_.assign(tasks_.size(), 0.0);
  }
  resume();
  ls_ = pol_.params().find("head.log_std")->offset;
  if (start_ == 0)
    for (int k = 0; k < HA_; ++k) pol_.params().data()[ls_ + k] = static_cast<float>(cfg_.init_log_std);
  total_updates_ = cfg_.iterations * static_cast<long>(cfg_.updates_per_iter);
  urng_ = policy::Rng(mix_seed(cfg_.seed, 99 + start_));
  if (cfg_.workers > 1 && worker_processes_enabled()) pool_ = std::make_unique<WorkerPool>(cfg_.workers);
}

// Restores head, critics, targets, optimisers and update count from last.ckpt, the CCS from
// linear_support.json; a fresh run keeps start_ at 0.
void MorlTrainer::resume() {
  std::vector<policy::TensorGroup> extra;
  start_ = state_.resume(pol_, opt_, &extra);
  if (start_ > 0) {
    const std::string what = "morl: " + run_dir_ + "/last.ckpt";
    auto group = [&](const std::string& name) -> const policy::TensorGroup& {
      for (auto& g : extra)
        if (g.name == name) return g;
      throw std::runtime_error(what + " lacks " + name);
    };
    const auto& st = group("morl_state");
    for (size_t i = 0; i < q_.size(); ++i) {
      const std::string q = critic_name('q', i), t = critic_name('t', i);
      policy::from_group(group(q), q_[i].params(), q);
      policy::from_group(group(t), t_[i].params(), t);
      restore_adamw(st, q + ".", oq_[i], what);
    }
    updates_ = static_cast<long>(find_tensor(st, "updates", what).data.at(0));
    if (!task_ms_.empty()) {  // each double as three floats that sum to it exactly
      const auto& ms = find_tensor(st, "task_ms", what).data;
      if (ms.size() != 3 * task_ms_.size()) throw std::runtime_error(what + ": task_ms holds another number of tasks");
      for (size_t t = 0; t < task_ms_.size(); ++t) task_ms_[t] = double(ms[3 * t]) + double(ms[3 * t + 1]) + double(ms[3 * t + 2]);
    }
    spdlog::info("morl: resuming at iteration {} ({} updates; the replay buffer refills)", start_, updates_);
  }
  if (use_ls_ && start_ > 0) {
    try {
      auto j = nlohmann::json::parse(read_file(ls_path_));
      if (j.value("iteration", -1L) != start_) throw std::runtime_error("it belongs to another iteration");
      lsup_ = LinearSupport::from_json(j);
    } catch (const std::exception& e) {
      spdlog::warn("morl: linear support not restored from {} ({}); it starts again from the extrema", ls_path_, e.what());
    }
  }
}

// Saves last.ckpt after iteration `it`: groups q1..qN, t1..tN, then morl_state (the critics'
// optimisers as q1.m, q1.v, q1.steps, q2.m, ..., then updates), and the CCS.
void MorlTrainer::save(long it) {
  policy::TensorGroup st{"morl_state", {}};
  std::vector<policy::TensorGroup> groups;
  for (size_t i = 0; i < q_.size(); ++i) {
    const std::string q = critic_name('q', i);
    append_adamw(q + ".", oq_[i], st.tensors);
    groups.push_back(policy::to_group(q, q_[i].params()));
  }
  for (size_t i = 0; i < t_.size(); ++i) groups.push_back(policy::to_group(critic_name('t', i), t_[i].params()));
  st.tensors.push_back({"updates", {1}, {static_cast<float>(updates_)}});
  if (!task_ms_.empty()) {  // a double as three floats (24 + 24 + 5 bits), so that a resumed run deals the same pairs
    std::vector<float> parts;
    for (double x : task_ms_) {
      const float hi = static_cast<float>(x), mid = static_cast<float>(x - hi);
      parts.insert(parts.end(), {hi, mid, static_cast<float>(x - hi - mid)});
    }
    st.tensors.push_back({"task_ms", {static_cast<int64_t>(task_ms_.size()), 3}, parts});
  }
  groups.push_back(std::move(st));
  state_.save(pol_, opt_, tok_, it, groups);
  if (use_ls_ && ranks::root()) {
    auto j = lsup_.to_json();
    j["iteration"] = it;
    write_file_atomic(ls_path_, j.dump(1) + "\n");
  }
}

// The episodes of iteration `it`, one preference each. With linear support each weight of M
// gets an equal share of the episodes, in shuffled order (GPI-LS draws from M uniformly): every
// weight runs whenever there are at least |M| episodes, and no weight is tied to the same tasks
// of the task cycle. support_set and deal receive M and each episode's index into it.
std::vector<EpisodeJob> MorlTrainer::make_jobs(long it, std::vector<Vec2>& support_set, std::vector<size_t>& deal) {
  if (use_ls_) {
    support_set = lsup_.next_weights(4);
    for (int e = 0; e < cfg_.episodes_per_iter; ++e) deal.push_back(e % support_set.size());
    policy::Rng sh(mix_seed(cfg_.seed, 77 + it));
    for (size_t i = deal.size(); i > 1; --i) std::swap(deal[i - 1], deal[sh.next_u64() % i]);
  }
  std::vector<EpisodeJob> jobs;
  if (es_) {  // antithetic pairs: one task, seed and preference, the gain shifted by +eps and -eps
    const int P = cfg_.episodes_per_iter / 2, A = pc_.action_dim;
    const std::vector<int> strata = es_strata(cfg_.seed, it, P, cfg_.es_shuffle);
    std::vector<size_t> slot;  // es_pairs_by_spread: pair p's task, each task's pairs together (the strata are shuffled)
    if (!task_ms_.empty()) {
      std::vector<double> spread(task_ms_.size());
      for (size_t t = 0; t < spread.size(); ++t) spread[t] = std::sqrt(task_ms_[t]);
      task_pairs_ = es_task_pairs(spread, P);
      for (size_t t = 0; t < task_pairs_.size(); ++t) slot.insert(slot.end(), task_pairs_[t], t);
    }
    for (int p = 0; p < P; ++p) {
      const uint64_t s = mix_seed(cfg_.seed, it * 1000 + p);
      policy::Rng r(s);
      float w_eff = static_cast<float>((strata[p] + r.uniform()) / P);  // stratified over [0, 1]
      if (single_w_ >= 0) w_eff = static_cast<float>(single_w_);
      std::vector<float> eps(A, 0.f);
      for (int a = 0; a < std::min(A, cfg_.es_axes); ++a) eps[a] = static_cast<float>(cfg_.es_sigma * r.normal());
      const std::string& task = slot.empty() ? tasks_[(it * P + p) % tasks_.size()] : tasks_[slot[p]];
      jobs.push_back({task, s % 1000000, w_eff, eps});
      for (auto& e : eps) e = -e;
      jobs.push_back({task, s % 1000000, w_eff, eps});
    }
    return jobs;
  }
  for (int e = 0; e < cfg_.episodes_per_iter; ++e) {
    uint64_t s = mix_seed(cfg_.seed, it * 1000 + e);
    policy::Rng r(s);
    float w_eff = static_cast<float>(r.uniform());
    if (use_ls_) w_eff = static_cast<float>(support_set[deal[e]][0]);
    if (single_w_ >= 0) w_eff = static_cast<float>(single_w_);
    jobs.push_back({tasks_[(it * cfg_.episodes_per_iter + e) % tasks_.size()], s % 1000000, w_eff, {}});
  }
  return jobs;
}

// Step 1: stochastic episodes with the current head on the worker processes (or threads); their decisions
// join the replay buffer and, with linear support, each weight's mean return joins the CCS.
Collected MorlTrainer::collect(long it) {
  std::vector<Vec2> support_set;
  std::vector<size_t> deal;
  const std::vector<EpisodeJob> jobs = make_jobs(it, support_set, deal);
  std::vector<EpisodeOut> outs(jobs.size());
  auto name = [&](size_t j) { return "collection episode " + jobs[j].task + " seed " + std::to_string(jobs[j].seed); };
  // Under mpirun each rank runs the episodes dealt to it (j % ranks) and the ranks share them.
  std::vector<size_t> local;
  for (size_t j = 0; j < jobs.size(); ++j)
    if (ranks::mine(j)) local.push_back(j);
  if (pool_) {
    eval::PolicyFile file(pol_, tok_);
    std::vector<PoolJob> pj;
    for (size_t j : local)
      pj.push_back(eval::policy_job(
          collect_kind, file.path(), [&](BinaryWriter& w) { put_collect_job(w, jobs[j], cfg_); }, name(j)));
    collect_kind.run(*pool_, pj, [&](size_t k, BinaryReader& reply) { outs[local[k]] = get_collected(reply); });
  } else {
    std::atomic<size_t> next{0};
    run_workers(cfg_.workers, [&] {
      SingleThreadOmp one;
      policy::Activations<float> act;
      std::map<std::string, std::unique_ptr<sim::Env>> envs;
      for (size_t k; (k = next++) < local.size();) {
        const size_t j = local[k];
        outs[j] = collect_episode(pol_, tok_, training_env(envs, jobs[j].task, pc_.image_size), jobs[j], cfg_, act);
      }
    });
  }
  // Under mpirun every rank gets every rank's episodes: the same replay buffer, the same updates.
  if (ranks::size() > 1)
    ranks::share_dealt(
        local, outs.size(), [&](BinaryWriter& w, size_t j) { put_collected(w, outs[j]); },
        [&](BinaryReader& rd, size_t j) { outs[j] = get_collected(rd); }, "collection episodes");
  Collected c;
  for (auto& o : outs) {
    c.success += o.success;
    for (int k = 0; k < K; ++k) c.returns[k] += o.returns[k] / outs.size();
    // Monte-Carlo vector returns, from the episode's end back (a horizon's end adds nothing)
    std::array<float, K> g{};
    for (size_t t = o.items.size(); t-- > 0;) {
      for (int k = 0; k < K; ++k) g[k] = o.items[t].r[k] + static_cast<float>(cfg_.gamma) * g[k];
      o.items[t].g = g;
    }
    if (!es_)
      for (auto& item : o.items) rb_.push(item);
  }
  c.success /= outs.size();
  if (es_) {
    c.es_spread = es_step(jobs, outs);
    for (size_t p = 0; p + 1 < outs.size(); p += 2) c.es_success_pairs += (outs[p].success != outs[p + 1].success) * 2.0 / outs.size();
  }
  if (use_ls_) {  // each weight's mean return over this iteration's episodes joins the CCS
    for (size_t m = 0; m < support_set.size(); ++m) {
      const Vec2& w = support_set[m];
      std::array<double, K> v{};
      int n_w = 0;
      for (size_t j = 0; j < jobs.size(); ++j)
        if (deal[j] == m) {
          for (int k = 0; k < K; ++k) v[k] += outs[j].returns[k];
          ++n_w;
        }
      const double u = static_cast<float>(w[0]);  // the weight the episodes really ran with
      if (n_w > 0) lsup_.add_solution({v[0] / n_w, v[1] / n_w}, {u, 1.0 - u});
    }
  }
  c.train_weights = support_set.size();
  return c;
}

// Step 2: updates_per_iter critic updates from replay batches of B = batch; the actor updates
// rarely during the critic warm-up, then every policy_delay critic updates.
UpdateStats MorlTrainer::update() {
  UpdateStats st;
  if (es_ || rb_.size < cfg_.batch) return st;
  // The update GEMMs are small (batch 128, width 256): one thread each is faster than an
  // OpenMP team, which stalls at every barrier when the other core is busy.
  SingleThreadOmp one_thread;
  UpdateScratch s;
  s.uu.resize(n_);
  s.c.resize(q_.size());
  s.ct.resize(t_.size());
  const int n_relabel = static_cast<int>(std::lround(cfg_.relabel * cfg_.batch));
  for (int u = 0; u < cfg_.updates_per_iter; ++u, ++updates_) {
    Batch b = sample(rb_, cfg_.batch, urng_);
    const bool mc_phase = updates_ < cfg_.mc_updates;  // Monte-Carlo returns hold at the episode's own w only
    if (!mc_phase && n_relabel > 0) b.w_data = b.w;
    if (!mc_phase)
      for (int i = 0; i < n_relabel; ++i) {
        const float w_eff = static_cast<float>(urng_.uniform());
        b.w[i * K + 0] = w_eff;
        b.w[i * K + 1] = 1.0f - w_eff;
      }
    critic_step(b, s, st);
    if (mc_phase) continue;  // the actor waits for calibrated critics
    bool in_warmup = cfg_.warmup && updates_ < cfg_.warmup_updates;
    if (updates_ % (in_warmup ? cfg_.warmup_actor_every : cfg_.policy_delay) == 0) actor_step(b, s, st);
  }
  return st;
}

// The target critics' value (B, K) of head `h`'s next action at z2 for each sample's w: the
// critic with the smaller scalarised value (MO-VLA Eq. 18) of two, the twins or, in an ensemble,
// two drawn afresh for each update (REDQ's in-target minimisation); capql samples the action
// (its log-probability into logp), gpi smooths tanh(mu) with clipped noise (TD3).
void MorlTrainer::next_value(const Policy& h, const Batch& b, UpdateScratch& s, std::vector<float>& v,
                             std::vector<float>& logp) {
  const int B = b.B, n = n_, HA = HA_;
  const float* log_std = pol_.params().data() + ls_;  // (HA)
  h.head_forward(b.z2.data(), b.w.data(), B, s.hc);  // mu (B, HA)
  std::vector<float> a2(static_cast<size_t>(B) * n);  // next actions (B, n)
  for (int i = 0; i < B; ++i) {
    const float* mu = s.hc.mu.data() + i * HA;
    if (cfg_.variant == "capql") {
      policy::squashed_sample<float>(mu, log_std, n, urng_, s.uu.data(), a2.data() + i * n);
      logp[i] = policy::squashed_log_prob<float>(mu, log_std, s.uu.data(), n);
    } else {
      for (int k = 0; k < n; ++k) {
        float e = std::clamp(static_cast<float>(0.2 * urng_.normal()), -0.5f, 0.5f);
        a2[i * n + k] = std::clamp(std::tanh(mu[k]) + e, -1.f, 1.f);
      }
    }
  }
  size_t j1 = 0, j2 = 1;
  if (t_.size() > 2) {
    j1 = urng_.next_u64() % t_.size();
    j2 = (j1 + 1 + urng_.next_u64() % (t_.size() - 1)) % t_.size();
  }
  t_[j1].forward(b.z2.data(), a2.data(), b.w.data(), B, s.ct[j1]);
  t_[j2].forward(b.z2.data(), a2.data(), b.w.data(), B, s.ct[j2]);
  auto pick = policy::min_scalarised(s.ct[j1].q.data(), s.ct[j2].q.data(), b.w.data(), B, K);
  for (int i = 0; i < B; ++i) {
    const float* qt = s.ct[pick[i] ? j2 : j1].q.data() + i * K;
    for (int k = 0; k < K; ++k) v[i * K + k] = qt[k];
  }
}

// One step of every critic towards y (B, K) = r + gamma (1 - done) (Q_t(z2, a2, w) - alpha
// log pi(a2)), Q_t the target critic with the smaller scalarised value w . Q; then Polyak
// averaging into the targets.
void MorlTrainer::critic_step(const Batch& b, UpdateScratch& s, UpdateStats& st) {
  const int B = b.B;
  std::vector<float> y(static_cast<size_t>(B) * K);
  if (updates_ < cfg_.mc_updates) {
    y = b.g;  // calibration: the Monte-Carlo returns of the episodes, at their own preference
  } else {
    std::vector<float> v(y.size()), logp(B, 0.f);
    next_value(pol_, b, s, v, logp);
    if (cfg_.bootstrap_gate) {  // bootstrap from the better of stage I's and this head's next action for w
      std::vector<float> vp(y.size()), lpp(B, 0.f);
      next_value(prior_, b, s, vp, lpp);
      for (int i = 0; i < B; ++i) {
        float sv = 0, sp = 0;
        for (int k = 0; k < K; ++k) {
          sv += b.w[i * K + k] * (v[i * K + k] - static_cast<float>(cfg_.alpha) * logp[i]);
          sp += b.w[i * K + k] * (vp[i * K + k] - static_cast<float>(cfg_.alpha) * lpp[i]);
        }
        if (sp > sv) {
          for (int k = 0; k < K; ++k) v[i * K + k] = vp[i * K + k];
          logp[i] = lpp[i];
        }
      }
    }
    for (int i = 0; i < B; ++i)
      for (int k = 0; k < K; ++k) {
        float yk = b.r[i * K + k] +
                   static_cast<float>(cfg_.gamma) * (1.f - b.done[i]) * (v[i * K + k] - static_cast<float>(cfg_.alpha) * logp[i]);
        if (cfg_.clip_targets) yk = std::clamp(yk, rb_.g_lo[k], rb_.g_hi[k]);
        y[i * K + k] = yk;
      }
  }
  // the loss is the sum over critics of each one's mean half squared error (B, K)
  const double N = static_cast<double>(q_.size());
  std::vector<float> d(y.size());  // dL/dQ (B, K) of one critic
  double l = 0;
  for (size_t c = 0; c < q_.size(); ++c) {
    q_[c].forward(b.z.data(), b.a.data(), b.w.data(), B, s.c[c]);
    for (size_t i = 0; i < y.size(); ++i) {
      const float e = s.c[c].q[i] - y[i];
      d[i] = e / (B * K);
      l += 0.5 * e * e / (B * K);
      st.q_mean += s.c[c].q[i] / (N * y.size());
    }
    q_[c].zero_grad();
    q_[c].backward(s.c[c], d.data(), nullptr);
    policy::clip_grad_norm(q_[c].params(), 10.0);
    oq_[c].step(q_[c].params(), cfg_.lr_critic);
    q_[c].params().polyak_into(t_[c].params(), static_cast<float>(cfg_.tau));
  }
  st.critic_loss += l * 2.0 / N;  // reported per pair of critics, as the twins always were
  ++st.critic_updates;
}

// The BC term beta |mean - prior mean|^2 (mean over the batch's whole chunks), with s.hc the
// head's forward at (b.z, w): adds its gradient to dmean (B, HA) and returns its value.
double MorlTrainer::bc_term(const Batch& b, const float* w, UpdateScratch& s, double beta,
                            std::vector<float>& dmean) const {
  if (!(beta > 0)) return 0;
  prior_.head_forward(b.z.data(), w, b.B, s.hp);
  double bl = 0;
  for (size_t i = 0; i < dmean.size(); ++i) {
    double d = s.hc.mean[i] - s.hp.mean[i];
    bl += d * d / dmean.size();
    dmean[i] += static_cast<float>(2 * beta * d / dmean.size());
  }
  return bl;
}

// One advantage-weighted step of the head (actor_loss "awr"): the executed actions a of the
// batch, weights exp(awr_beta * A / std(A)) clipped at awr_clip and divided by their mean, with
// A = w . Q(z, a) - w . Q(z, tanh(mu(z, w))) from the mean of the critics; loss
// sum_i wt_i |mean_i - a_i|^2 / (B n) over the executed part, plus the BC term. w is the
// preference the action was taken with, never a relabelled one: regressing onto an action taken
// for another preference would teach the head that preference's behaviour.
void MorlTrainer::awr_step(const Batch& b, UpdateScratch& s, UpdateStats& st, double beta) {
  const float* w = b.w_data.empty() ? b.w.data() : b.w_data.data();  // (B, K)
  const int B = b.B, n = n_, HA = HA_;
  pol_.head_forward(b.z.data(), w, B, s.hc);  // mu, mean (B, HA)
  std::vector<float> api(static_cast<size_t>(B) * n);
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < n; ++k) api[i * n + k] = s.hc.mean[i * HA + k];
  // w . (mean over the critics of Q(z, a_i)) for actions a (B, n)
  auto scalar = [&](const float* a, std::vector<double>& out) {
    out.assign(B, 0.0);
    for (size_t c = 0; c < q_.size(); ++c) {
      q_[c].forward(b.z.data(), a, w, B, s.c[c]);
      for (int i = 0; i < B; ++i)
        for (int k = 0; k < K; ++k) out[i] += w[i * K + k] * s.c[c].q[i * K + k] / q_.size();
    }
  };
  std::vector<double> adv, vpi;
  scalar(b.a.data(), adv);
  scalar(api.data(), vpi);
  double mean_a = 0, var_a = 0;
  for (int i = 0; i < B; ++i) {
    adv[i] -= vpi[i];
    mean_a += adv[i] / B;
  }
  for (int i = 0; i < B; ++i) var_a += (adv[i] - mean_a) * (adv[i] - mean_a) / B;
  const double sd = std::sqrt(var_a) + 1e-6;
  std::vector<double> wt(B);
  double wsum = 0;
  for (int i = 0; i < B; ++i) {
    wt[i] = std::min(std::exp(cfg_.awr_beta * adv[i] / sd), cfg_.awr_clip);
    wsum += wt[i] / B;
  }
  std::vector<float> dmean(static_cast<size_t>(B) * HA, 0.f);
  double lp = 0;
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < n; ++k) {
      const double d = s.hc.mean[i * HA + k] - b.a[i * n + k], g = wt[i] / wsum / (B * n);
      lp += g * d * d;
      dmean[i * HA + k] = static_cast<float>(2 * g * d);
    }
  const double bl = bc_term(b, w, s, beta, dmean);
  st.actor_loss += lp;
  st.bc_loss += bl;
  ++st.actor_updates;
  pol_.zero_grad();
  pol_.head_backward(s.hc, nullptr, dmean.data(), nullptr);
  policy::clip_grad_norm(pol_.params(), 1.0, train_prefix_);
  opt_.step(pol_.params(), actor_lr(), train_prefix_);
}

// One step of the head: reparameterised actions at = tanh(mu + exp(log_std) eps) (B, n),
// loss -w . Q(z, at, w) / mean |w . Q| (+ alpha log pi for capql) + beta |mean - prior mean|^2
// with beta annealed from bc_start to bc_end; log_std is then clamped to [-5, 0].
void MorlTrainer::actor_step(const Batch& b, UpdateScratch& s, UpdateStats& st) {
  const int B = b.B, n = n_, HA = HA_;
  const float* log_std = pol_.params().data() + ls_;  // (HA)
  double prog = total_updates_ > 0 ? std::min(1.0, double(updates_) / total_updates_) : 1.0;
  double beta = cfg_.bc_reg ? cfg_.bc_start + (cfg_.bc_end - cfg_.bc_start) * prog : 0.0;
  if (cfg_.actor_loss == "awr") {
    awr_step(b, s, st, beta);
    return;
  }
  pol_.head_forward(b.z.data(), b.w.data(), B, s.hc);  // mu, mean (B, HA)
  std::vector<float> eps(static_cast<size_t>(B) * n), at(static_cast<size_t>(B) * n);
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < n; ++k) {
      float e = static_cast<float>(urng_.normal());
      eps[i * n + k] = e;
      at[i * n + k] = std::tanh(s.hc.mu[i * HA + k] + std::exp(log_std[k]) * e);
    }
  const size_t N = q_.size();
  for (size_t c = 0; c < N; ++c) q_[c].forward(b.z.data(), at.data(), b.w.data(), B, s.c[c]);
  // capql follows, per sample, the critic with the smallest scalarised value; gpi their mean
  std::vector<size_t> pk(B, 0);
  for (int i = 0; i < B; ++i) {
    double lo = 0;
    for (size_t c = 0; c < N; ++c) {
      double v = 0;
      for (int k = 0; k < K; ++k) v += b.w[i * K + k] * s.c[c].q[i * K + k];
      if (c == 0 || v < lo) lo = v, pk[i] = c;
    }
  }
  // Q term normalised by mean |w . Q| (detached, at least 1), as TD3+BC, so that the BC weight
  // means the same at any return scale.
  double qs = 0;
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < K; ++k) {
      double q = 0;
      for (size_t c = 0; c < N; ++c) q += s.c[c].q[i * K + k] / N;
      qs += std::fabs(b.w[i * K + k] * q) / B;
    }
  qs = std::max(qs, 1.0);
  std::vector<std::vector<float>> dq(N, std::vector<float>(static_cast<size_t>(B) * K, 0.f));  // dL/dQ (B, K) per critic
  double lp = 0;
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < K; ++k) {
      float g = -b.w[i * K + k] / static_cast<float>(B * qs);
      if (cfg_.variant == "gpi") {
        for (size_t c = 0; c < N; ++c) {
          dq[c][i * K + k] = g / N;
          lp -= b.w[i * K + k] * s.c[c].q[i * K + k] / (N * B * qs);
        }
      } else {
        dq[pk[i]][i * K + k] = g;
        lp -= b.w[i * K + k] * s.c[pk[i]].q[i * K + k] / (B * qs);
      }
    }
  std::vector<float> da(static_cast<size_t>(B) * n, 0.f);  // dL/dat (B, n)
  for (size_t c = 0; c < N; ++c) q_[c].backward(s.c[c], dq[c].data(), da.data());  // critic grads are zeroed before their next step
  std::vector<float> dmu(static_cast<size_t>(B) * HA, 0.f), dmean(static_cast<size_t>(B) * HA, 0.f),
      dls(HA, 0.f);  // dL/dmu, dL/dmean (B, HA), dL/dlog_std (HA)
  for (int i = 0; i < B; ++i)
    for (int k = 0; k < n; ++k) {
      float a = at[i * n + k], du = da[i * n + k] * (1 - a * a);
      dmu[i * HA + k] += du;
      dls[k] += du * std::exp(log_std[k]) * eps[i * n + k];
    }
  if (cfg_.variant == "capql" && cfg_.alpha > 0) {
    float g = static_cast<float>(cfg_.alpha / (B * qs));
    for (int i = 0; i < B; ++i) {
      for (int k = 0; k < n; ++k) s.uu[k] = s.hc.mu[i * HA + k] + std::exp(log_std[k]) * eps[i * n + k];
      lp += g * policy::squashed_log_prob<float>(s.hc.mu.data() + i * HA, log_std, s.uu.data(), n);
      policy::squashed_rsample_log_prob_backward<float>(s.hc.mu.data() + i * HA, log_std, eps.data() + i * n, n, g,
                                                        dmu.data() + i * HA, dls.data());
    }
  }
  const double bl = bc_term(b, b.w.data(), s, beta, dmean);  // dmean is zero before it
  st.actor_loss += lp;
  st.bc_loss += bl;
  ++st.actor_updates;
  pol_.zero_grad();
  pol_.head_backward(s.hc, dmu.data(), dmean.data(), nullptr);
  float* gls = pol_.params().grad() + ls_;
  for (int k = 0; k < HA; ++k) gls[k] += dls[k];
  policy::clip_grad_norm(pol_.params(), 1.0, train_prefix_);
  opt_.step(pol_.params(), actor_lr(), train_prefix_);
  // keep the exploration noise in a sane range (CAPQL clamps log_std to [-20, 2])
  float* lsv = pol_.params().data() + ls_;
  for (int k = 0; k < HA; ++k) lsv[k] = std::clamp(lsv[k], -5.f, 0.f);
}

// One Adam step of the gain branch from the iteration's antithetic pairs (actor_loss "es").
// Pair p ran at w_p with shifts +eps_p and -eps_p. With J_p = w_p . R + es_success * S (S an
// episode's success, 0 or 1), d_p = (J_p+ - J_p-) / rms(d) estimates, up to a positive factor,
// the directional derivative of J along eps_p, so d_p eps_p estimates J's gradient with respect
// to the gain's pre-tanh output at w_p (the same on every chunk step). The loss
// -sum_p d_p <pre(w_p), eps_p> / (P sigma) goes down that estimate at each pair's own
// preference. With es_relabel M, row (p, m) scores pair p at w_pm (m = 0: w_p itself; the rest
// w_p + m / M round [0, 1), or within this iteration's relabel_radius() of w_p) and the loss sums over the P M
// rows, each at its own w_pm. A branch that reads the task reads each row's pair's instruction.
// With es_norm_bins n > 1 each row is divided by the rms of its own bin of w_pm instead.
// Returns rms(d) (0, and no step, when every pair scored alike).
double MorlTrainer::es_step(const std::vector<EpisodeJob>& jobs, const std::vector<EpisodeOut>& outs) {
  const int P = static_cast<int>(jobs.size() / 2), A = pc_.action_dim, HA = HA_;
  const int M = single_w_ >= 0 ? 1 : cfg_.es_relabel, R = P * M;
  std::vector<double> d(R);
  std::vector<float> w(static_cast<size_t>(R) * K);
  double ms = 0;
  const double radius = relabel_radius();
  for (int p = 0; p < P; ++p)
    for (int m = 0; m < M; ++m) {
      const int i = p * M + m;
      const float we = es_relabel_weight(jobs[2 * p].w_eff, m, M, radius);
      w[i * K + 0] = we;
      w[i * K + 1] = 1.0f - we;
      for (int k = 0; k < K; ++k) d[i] += w[i * K + k] * (outs[2 * p].returns[k] - outs[2 * p + 1].returns[k]);
      d[i] += cfg_.es_success * (double(outs[2 * p].success) - double(outs[2 * p + 1].success));
      ms += d[i] * d[i] / R;
    }
  std::vector<float> bags;  // (R, vocab_size) when the branch reads the task, else empty
  if (pc_.reads_task()) {
    gain_bags_.clear();
    for (int p = 0; p < P; ++p) {
      const std::vector<float> bag = policy::instruction_bag(outs[2 * p].tokens, pc_);
      if (std::find(gain_bags_.begin(), gain_bags_.end(), bag) == gain_bags_.end()) gain_bags_.push_back(bag);
      for (int m = 0; m < M; ++m) bags.insert(bags.end(), bag.begin(), bag.end());
    }
  }
  const double rms = std::sqrt(ms);
  if (!(rms > 1e-9)) return 0;
  std::vector<float> w_eff(R);
  for (int i = 0; i < R; ++i) w_eff[i] = w[i * K];
  // one bin keeps rms itself (not es_row_scales' own sum), so runs without bins rerun to the same bytes
  const std::vector<double> scale = cfg_.es_norm_bins > 1 ? es_row_scales(w_eff, d, cfg_.es_norm_bins)
                                                          : std::vector<double>(R, rms);
  // es_pairs_by_spread: a row of a task with n_t of the P pairs weighs (P / T) / n_t, and each task's
  // running spread takes in this iteration's scaled rows
  std::vector<double> u(R, 1.0);
  if (!task_ms_.empty()) {
    const size_t T = task_ms_.size();
    const std::vector<int>& pairs = task_pairs_;  // make_jobs' deal for these jobs
    std::vector<int> task(P);
    std::vector<double> ms(T, 0.0);
    for (int p = 0; p < P; ++p)
      task[p] = static_cast<int>(std::find(tasks_.begin(), tasks_.end(), jobs[2 * p].task) - tasks_.begin());
    for (int i = 0; i < R; ++i) {
      const int t = task[i / M];
      u[i] = double(P) / T / pairs[t];
      if (scale[i] > 1e-9) ms[t] += (d[i] / scale[i]) * (d[i] / scale[i]) / (pairs[t] * M);
    }
    for (size_t t = 0; t < T; ++t)  // every task ran at least one pair
      task_ms_[t] = task_ms_[t] > 0 ? (1 - kTaskSpreadRate) * task_ms_[t] + kTaskSpreadRate * ms[t] : ms[t];
  }
  const policy::HeadCache<float> hc = gain_forward(w, bags);
  std::vector<float> dpre(static_cast<size_t>(R) * HA);
  for (int i = 0; i < R; ++i)
    for (int k = 0; k < HA; ++k)
      dpre[i * HA + k] = scale[i] > 1e-9 ? static_cast<float>(-u[i] * d[i] / scale[i] * jobs[2 * (i / M)].gain_shift[k % A] /
                                                              (cfg_.es_sigma * R))
                                         : 0.f;
  pol_.zero_grad();
  pol_.head_backward(hc, nullptr, nullptr, nullptr, dpre.data());
  opt_.step(pol_.params(), actor_lr(), train_prefix_);
  return rms;
}

// A value in this iteration (the actor's rate, the relabelling radius): start, or with end >= 0
// its cosine from start at the first iteration to end at the last.
double MorlTrainer::annealed(double start, double end) const {
  if (end < 0) return start;
  const policy::LrSchedule s{policy::LrShape::kCosine, start, end, 0, cfg_.iterations - 1};
  return s.at(it_);
}

// The head's forward at preferences w (B, K) on zero features: the gain reads the preference
// alone, or where the branch reads the task the preference and the instructions' bags (B, vocab_size).
policy::HeadCache<float> MorlTrainer::gain_forward(const std::vector<float>& w, const std::vector<float>& bags) const {
  const int B = static_cast<int>(w.size() / K);
  const std::vector<float> z(static_cast<size_t>(B) * zd_, 0.f);
  policy::HeadCache<float> hc;
  pol_.head_forward(z.data(), w.data(), B, hc, bags.empty() ? nullptr : bags.data());
  return hc;
}

// The gain per action axis (first chunk step) at w_eff = 0, 0.5 and 1, for the metrics; with
// a branch that reads the task the mean over the last es step's instructions (null before the first).
nlohmann::json MorlTrainer::gains() const {
  if (!pc_.residual_gain || (pc_.reads_task() && gain_bags_.empty())) return nullptr;
  const std::vector<float> w3 = {0.f, 1.f, 0.5f, 0.5f, 1.f, 0.f};
  const size_t nb = pc_.reads_task() ? gain_bags_.size() : 1;
  std::vector<float> w, bags;
  for (size_t t = 0; t < nb; ++t) {
    w.insert(w.end(), w3.begin(), w3.end());
    if (pc_.reads_task())
      for (int i = 0; i < 3; ++i) bags.insert(bags.end(), gain_bags_[t].begin(), gain_bags_[t].end());
  }
  const policy::HeadCache<float> hc = gain_forward(w, bags);
  nlohmann::json j = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) {
    std::vector<double> g(pc_.action_dim, 0.0);
    for (size_t t = 0; t < nb; ++t)
      for (int a = 0; a < pc_.action_dim; ++a) g[a] += (1.0 + pc_.residual_scale * hc.ro[(t * 3 + i) * HA_ + a]) / nb;
    j.push_back(g);
  }
  return j;
}

// The end-of-run evaluation (eval.json, eval.md) over the five preference words, or at the
// trained weight alone for a single-objective baseline; its summary for final.ckpt's manifest.
nlohmann::json MorlTrainer::evaluate() {
  eval::EvalGrid g;
  g.tasks = tasks_;
  g.keep_ratios = {cfg_.keep_ratio};
  g.preferences.clear();
  if (single_w_ >= 0)
    g.preferences.push_back(parse_preference_item(single_w_ > 0 ? "1,0" : "0,1"));
  else
    for (const char* word : {"precisely", "carefully", "balanced", "swiftly", "rapidly"})
      g.preferences.push_back(parse_preference_item(word));
  g.episodes = cfg_.eval_episodes;
  g.workers = cfg_.workers;
  g.exec_steps = cfg_.exec_steps;
  auto rep = eval::evaluate_to_json(pol_, tok_, g, run_dir_ + "/eval.json", quiet_);
  auto j = rep.to_json();
  if (ranks::root()) write_file_atomic(run_dir_ + "/eval.md", rep.markdown());
  return {{"protocol", std::string(single_w_ >= 0 ? "eval_episodes per task at the trained weight"
                                                  : "eval_episodes per task and preference word") +
                           ", keep " + std::to_string(cfg_.keep_ratio)},
          {"cells", j["cells"]},
          {"fronts", j["fronts"]}};
}

std::string MorlTrainer::train(long stop_at) {
  Progress bar("morl", cfg_.iterations - start_, quiet_ || !ranks::root());
  for (long it = start_; it < cfg_.iterations; ++it) {
    it_ = it;
    auto t0 = std::chrono::steady_clock::now();
    const Collected c = collect(it);
    auto t1c = std::chrono::steady_clock::now();
    const UpdateStats u = update();
    auto t2c = std::chrono::steady_clock::now();
    const int nq = u.critic_updates, npi = u.actor_updates;
    nlohmann::json row = {{"step", it + 1},
                {"updates", updates_},
                {"rollout_success", c.success},
                {"return_efficiency", c.returns[0]},
                {"return_safety", c.returns[1]},
                {"critic_loss", nq ? u.critic_loss / nq : 0.0},
                {"actor_loss", npi ? u.actor_loss / npi : 0.0},
                {"bc_loss", npi ? u.bc_loss / npi : 0.0},
                {"q_mean", nq ? u.q_mean / nq : 0.0},
                {"buffer", rb_.size},
                {"collect_s", std::chrono::duration<double>(t1c - t0).count()},
                {"update_s", std::chrono::duration<double>(t2c - t1c).count()},
                {"train_weights", c.train_weights},
                {"ccs_size", lsup_.ccs().size()},
                {"es_spread", c.es_spread},
                {"es_success_pairs", c.es_success_pairs},
                {"gain_w0_half_w1", gains()},
                {"lr_actor", actor_lr()},
                {"es_relabel_radius", relabel_radius()}};
    if (!task_pairs_.empty()) row["es_task_pairs"] = task_pairs_;
    state_.log(row);
    bar.tick(1, "success " + std::to_string(static_cast<int>(100 * c.success)) + "%");
    if (it + 1 < cfg_.iterations && ((it + 1) % 5 == 0 || (stop_at > 0 && it + 1 == stop_at))) save(it + 1);
    if (stop_at > 0 && it + 1 == stop_at && it + 1 < cfg_.iterations) {
      bar.finish();
      throw TrainingStopped("stopped at iteration " + std::to_string(stop_at) + "; run again to resume");
    }
  }
  bar.finish();
  save(cfg_.iterations);
  nlohmann::json manifest = {{"name", "sieve-policy"}, {"stage", "morl"}, {"init", cfg_.init}, {"config", cfg_.to_json()}};
  if (cfg_.eval_episodes > 0) manifest["evaluation"] = evaluate();
  std::string final_path = run_dir_ + "/final.ckpt";
  if (ranks::root()) policy::save_checkpoint(final_path, pol_, tok_, manifest.dump());
  return final_path;
}

}  // namespace

std::string train_morl(const MorlConfig& cfg, const std::string& run_dir, bool quiet, long stop_at) {
  return MorlTrainer(cfg, run_dir, quiet).train(stop_at);
}

}  // namespace sieve::learn
