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

#include "common/files.h"
#include "common/progress.h"
#include "eval/controller.h"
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
  std::vector<float> z, z2, a, r, w, done;
  Replay(int zd_, int ad_, long cap_) : zd(zd_), ad(ad_), cap(cap_) {
    z.resize(cap * zd);
    z2.resize(cap * zd);
    a.resize(cap * ad);
    r.resize(cap * K);
    w.resize(cap * K);
    done.resize(cap);
  }
  struct Item {
    std::vector<float> z, z2, a;
    std::array<float, K> r{}, w{};
    bool done = false;
  };
  void push(const Item& it) {
    long i = head;
    std::copy(it.z.begin(), it.z.end(), z.begin() + i * zd);
    std::copy(it.z2.begin(), it.z2.end(), z2.begin() + i * zd);
    std::copy(it.a.begin(), it.a.end(), a.begin() + i * ad);
    for (int k = 0; k < K; ++k) {
      r[i * K + k] = it.r[k];
      w[i * K + k] = it.w[k];
    }
    done[i] = it.done ? 1.f : 0.f;
    head = (head + 1) % cap;
    size = std::min(size + 1, cap);
  }
};

struct Batch {
  int B = 0;
  std::vector<float> z, z2, a, r, w, done;
};

Batch sample(const Replay& rb, int B, policy::Rng& rng) {
  Batch b;
  b.B = B;
  b.z.resize(B * rb.zd);
  b.z2.resize(B * rb.zd);
  b.a.resize(B * rb.ad);
  b.r.resize(B * K);
  b.w.resize(B * K);
  b.done.resize(B);
  for (int i = 0; i < B; ++i) {
    long j = static_cast<long>(rng.next_u64() % static_cast<uint64_t>(rb.size));
    std::copy_n(rb.z.begin() + j * rb.zd, rb.zd, b.z.begin() + i * rb.zd);
    std::copy_n(rb.z2.begin() + j * rb.zd, rb.zd, b.z2.begin() + i * rb.zd);
    std::copy_n(rb.a.begin() + j * rb.ad, rb.ad, b.a.begin() + i * rb.ad);
    for (int k = 0; k < K; ++k) {
      b.r[i * K + k] = rb.r[j * K + k];
      b.w[i * K + k] = rb.w[j * K + k];
    }
    b.done[i] = rb.done[j];
  }
  return b;
}

struct EpisodeJob {
  std::string task;
  uint64_t seed;
  float w_eff;
};

struct EpisodeOut {
  std::vector<Replay::Item> items;
  bool success = false;
  std::array<double, K> returns{};
};

// One stochastic episode with the current head; records a replay item per decision.
EpisodeOut run_episode(const Policy& pol, const policy::Tokenizer& tok, sim::Env& env, const EpisodeJob& job,
                       const MorlConfig& cfg, policy::Activations<float>& act, policy::Rng& rng) {
  const auto& pc = pol.config();
  const int A = pc.action_dim, HA = pc.act_dim(), n = cfg.exec_steps * A;
  EpisodeOut out;
  env.reset(job.seed, -1);
  auto tokens = tok.encode(env.instruction(), pc.max_instr_len);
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

}  // namespace

MorlConfig MorlConfig::from_json(const nlohmann::json& j) {
  check_keys(j, {"stage", "init", "tasks", "variant", "head", "fresh_head", "weights", "bc_reg", "warmup", "iterations",
                 "episodes_per_iter",
                 "updates_per_iter", "batch", "gamma", "tau", "alpha", "lr_actor", "lr_critic", "warmup_updates",
                 "warmup_actor_every", "policy_delay", "bc_start", "bc_end", "keep_ratio", "init_log_std", "exec_steps", "buffer",
                 "critic_hidden", "workers", "eval_episodes", "seed"},
             "morl config");
  MorlConfig c;
  try {
#define GET(k) read_key(j, #k, c.k)
    GET(init); GET(tasks); GET(variant); GET(head); GET(fresh_head); GET(weights); GET(bc_reg); GET(warmup); GET(iterations);
    GET(episodes_per_iter); GET(updates_per_iter); GET(batch); GET(gamma); GET(tau); GET(alpha);
    GET(lr_actor); GET(lr_critic); GET(warmup_updates); GET(warmup_actor_every); GET(policy_delay);
    GET(bc_start); GET(bc_end); GET(keep_ratio); GET(init_log_std); GET(exec_steps); GET(buffer); GET(critic_hidden);
    GET(workers); GET(eval_episodes); GET(seed);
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
  if (!(c.keep_ratio > 0 && c.keep_ratio <= 1)) throw std::invalid_argument("morl config: keep_ratio must lie in (0, 1]");
  if (c.buffer < c.batch || c.policy_delay < 1 || c.warmup_actor_every < 1)
    throw std::invalid_argument("morl config: buffer >= batch, policy_delay >= 1, warmup_actor_every >= 1");
  for (const auto& t : c.tasks) sim::resolve_tasks(t);
  return c;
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
  return j;
}

std::string train_morl(const MorlConfig& cfg_in, const std::string& run_dir, bool quiet, long stop_at) {
  MorlConfig cfg = cfg_in;
  if (cfg.init.empty()) throw std::invalid_argument("morl: no stage-I checkpoint (\"init\")");
  std::vector<std::string> tasks;
  for (const auto& t : cfg.tasks.empty() ? std::vector<std::string>{"all"} : cfg.tasks)
    for (auto& n : sim::resolve_tasks(t)) tasks.push_back(n);
  auto ck = policy::load_checkpoint(cfg.init);
  const Policy prior = ck.make_policy();  // frozen stage-I policy: backbone features, BC target head
  const policy::Tokenizer tok = ck.tokenizer;
  policy::PolicyConfig pc = prior.config();
  if (cfg.exec_steps < 1 || cfg.exec_steps > pc.chunk)
    throw std::invalid_argument("morl: exec_steps must be 1.." + std::to_string(pc.chunk));
  pc.head = cfg.head == "concat" ? policy::HeadKind::kConcat : policy::HeadKind::kFilm;
  Policy pol(pc, cfg.seed);
  if (pc.head == prior.config().head && !cfg.fresh_head) {
    pol.params().copy_values_from(prior.params());
  } else {  // a fresh head (other kind, or fresh_head) on the stage-I backbone
    auto& dst = pol.params();
    const auto& src = prior.params();
    for (size_t i = 0; i < dst.slices().size(); ++i) {
      const auto& s = dst.slice(i);
      if (s.name.rfind(Policy::kHeadPrefix, 0) == 0 && s.name != "head.log_std") continue;
      const auto* o = src.find(s.name);
      if (!o || o->shape != s.shape) throw std::runtime_error("morl: stage-I checkpoint lacks " + s.name);
      std::copy_n(src.data() + o->offset, s.size, dst.data() + s.offset);
    }
  }
  const int zd = pc.z_dim(), HA = pc.act_dim(), n = cfg.exec_steps * pc.action_dim;
  policy::CriticConfig cc;
  cc.z_dim = zd;
  cc.act_dim = n;
  cc.pref_dim = K;
  cc.hidden = cfg.critic_hidden;
  VectorCritic q1(cc, mix_seed(cfg.seed, 1)), q2(cc, mix_seed(cfg.seed, 2)), t1(cc, 1), t2(cc, 1);
  t1.params().copy_values_from(q1.params());
  t2.params().copy_values_from(q2.params());
  policy::AdamWConfig ac;
  ac.weight_decay = 0.0;
  policy::AdamW opt(pol.params(), ac), o1(q1.params(), ac), o2(q2.params(), ac);

  RunState state(run_dir, cfg.to_json());
  std::vector<policy::TensorGroup> extra;
  long start = state.resume(pol, opt, &extra);
  long updates = 0;
  if (start > 0) {
    auto group = [&](const std::string& name) -> const policy::TensorGroup& {
      for (auto& g : extra)
        if (g.name == name) return g;
      throw std::runtime_error("morl: " + run_dir + "/last.ckpt lacks " + name);
    };
    policy::from_group(group("q1"), q1.params(), "q1");
    policy::from_group(group("q2"), q2.params(), "q2");
    policy::from_group(group("t1"), t1.params(), "t1");
    policy::from_group(group("t2"), t2.params(), "t2");
    const auto& st = group("morl_state");
    if (st.tensors.size() != 7) throw std::runtime_error("morl: bad morl_state in last.ckpt");
    o1.m() = st.tensors[0].data;
    o1.v() = st.tensors[1].data;
    o1.steps().assign(st.tensors[2].data.begin(), st.tensors[2].data.end());
    o2.m() = st.tensors[3].data;
    o2.v() = st.tensors[4].data;
    o2.steps().assign(st.tensors[5].data.begin(), st.tensors[5].data.end());
    updates = static_cast<long>(st.tensors[6].data.at(0));
    spdlog::info("morl: resuming at iteration {} ({} updates; the replay buffer refills)", start, updates);
  }
  // Preferences: the GPI-LS outer loop, or uniform.
  const bool use_ls = cfg.weights == "linear_support" || (cfg.weights == "auto" && cfg.variant == "gpi");
  // Single-objective baselines train at one weight only: w_eff = 1 (efficiency) or 0 (safety).
  const double single_w = cfg.weights == "efficiency" ? 1.0 : cfg.weights == "safety" ? 0.0 : -1.0;
  const std::string ls_path = run_dir + "/linear_support.json";
  LinearSupport lsup;
  if (use_ls && start > 0) {
    try {
      auto j = nlohmann::json::parse(read_file(ls_path));
      if (j.value("iteration", -1L) != start) throw std::runtime_error("it belongs to another iteration");
      lsup = LinearSupport::from_json(j);
    } catch (const std::exception& e) {
      spdlog::warn("morl: linear support not restored from {} ({}); it starts again from the extrema", ls_path, e.what());
    }
  }
  auto save = [&](long it) {
    auto adam_group = [](const std::string& p, policy::AdamW& o, std::vector<policy::NamedTensor>& v) {
      v.push_back({p + "m", {static_cast<int64_t>(o.m().size())}, o.m()});
      v.push_back({p + "v", {static_cast<int64_t>(o.v().size())}, o.v()});
      std::vector<float> s(o.steps().begin(), o.steps().end());
      v.push_back({p + "steps", {static_cast<int64_t>(s.size())}, s});
    };
    policy::TensorGroup st{"morl_state", {}};
    adam_group("q1.", o1, st.tensors);
    adam_group("q2.", o2, st.tensors);
    st.tensors.push_back({"updates", {1}, {static_cast<float>(updates)}});
    state.save(pol, opt, tok, it,
               {policy::to_group("q1", q1.params()), policy::to_group("q2", q2.params()),
                policy::to_group("t1", t1.params()), policy::to_group("t2", t2.params()), st});
    if (use_ls) {
      auto j = lsup.to_json();
      j["iteration"] = it;
      write_file_atomic(ls_path, j.dump(1) + "\n");
    }
  };

  Replay rb(zd, n, cfg.buffer);
  const size_t ls = pol.params().find("head.log_std")->offset;
  if (start == 0)
    for (int k = 0; k < HA; ++k) pol.params().data()[ls + k] = static_cast<float>(cfg.init_log_std);
  const long total_updates = cfg.iterations * static_cast<long>(cfg.updates_per_iter);
  Progress bar("morl", cfg.iterations - start, quiet);
  policy::Rng urng(mix_seed(cfg.seed, 99 + start));

  for (long it = start; it < cfg.iterations; ++it) {
    auto t0 = std::chrono::steady_clock::now();
    // 1. Collect: stochastic episodes with the current head, one preference per episode.
    std::vector<EpisodeJob> jobs;
    // With linear support each weight of M gets an equal share of the episodes, in shuffled
    // order (GPI-LS draws from M uniformly): every weight runs whenever there are at least |M|
    // episodes, and no weight is tied to the same tasks of the task cycle.
    std::vector<Vec2> support_set;
    std::vector<size_t> deal;
    if (use_ls) {
      support_set = lsup.next_weights(4);
      for (int e = 0; e < cfg.episodes_per_iter; ++e) deal.push_back(e % support_set.size());
      policy::Rng sh(mix_seed(cfg.seed, 77 + it));
      for (size_t i = deal.size(); i > 1; --i) std::swap(deal[i - 1], deal[sh.next_u64() % i]);
    }
    for (int e = 0; e < cfg.episodes_per_iter; ++e) {
      uint64_t s = mix_seed(cfg.seed, it * 1000 + e);
      policy::Rng r(s);
      float w_eff = static_cast<float>(r.uniform());
      if (use_ls) w_eff = static_cast<float>(support_set[deal[e]][0]);
      if (single_w >= 0) w_eff = static_cast<float>(single_w);
      jobs.push_back({tasks[(it * cfg.episodes_per_iter + e) % tasks.size()], s % 1000000, w_eff});
    }
    std::vector<EpisodeOut> outs(jobs.size());
    std::atomic<size_t> next{0};
    run_workers(cfg.workers, [&] {
      SingleThreadOmp one;
      policy::Activations<float> act;
      std::map<std::string, std::unique_ptr<sim::Env>> envs;
      for (size_t j; (j = next++) < jobs.size();) {
        auto& env = envs[jobs[j].task];
        if (!env) {
          sim::EnvConfig ec;
          ec.image_size = pc.image_size;
          ec.train_randomize = true;
          ec.lazy_images = true;
          env = std::make_unique<sim::Env>(jobs[j].task, ec);
        }
        policy::Rng rng(mix_seed(jobs[j].seed, 17));
        outs[j] = run_episode(pol, tok, *env, jobs[j], cfg, act, rng);
      }
    });
    double succ = 0;
    std::array<double, K> ret{};
    for (auto& o : outs) {
      succ += o.success;
      for (int k = 0; k < K; ++k) ret[k] += o.returns[k] / outs.size();
      for (auto& item : o.items) rb.push(item);
    }
    succ /= outs.size();
    if (use_ls) {  // each weight's mean return over this iteration's episodes joins the CCS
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
        if (n_w > 0) lsup.add_solution({v[0] / n_w, v[1] / n_w}, {u, 1.0 - u});
      }
    }
    auto t1c = std::chrono::steady_clock::now();

    // 2. Updates from the replay buffer.
    double lq = 0, lpi = 0, lbc = 0, qmean = 0;
    int nq = 0, npi = 0;
    if (rb.size >= cfg.batch) {
      // The update GEMMs are small (batch 128, width 256): one thread each is faster than an
      // OpenMP team, which stalls at every barrier when the other core is busy.
      SingleThreadOmp one_thread;
      policy::HeadCache<float> hc, hp;
      policy::CriticCache<float> c1, c2, ct1, ct2;
      const int B = cfg.batch;
      const float* log_std = pol.params().data() + ls;
      std::vector<float> uu(n);  // one sample's pre-tanh action
      for (int u = 0; u < cfg.updates_per_iter; ++u, ++updates) {
        Batch b = sample(rb, B, urng);
        // Critic target from the target critic with the smaller scalarised value.
        pol.head_forward(b.z2.data(), b.w.data(), B, hc);
        std::vector<float> a2(static_cast<size_t>(B) * n), logp(B, 0.f);
        for (int i = 0; i < B; ++i) {
          const float* mu = hc.mu.data() + i * HA;
          if (cfg.variant == "capql") {
            policy::squashed_sample<float>(mu, log_std, n, urng, uu.data(), a2.data() + i * n);
            logp[i] = policy::squashed_log_prob<float>(mu, log_std, uu.data(), n);
          } else {
            for (int k = 0; k < n; ++k) {
              float e = std::clamp(static_cast<float>(0.2 * urng.normal()), -0.5f, 0.5f);
              a2[i * n + k] = std::clamp(std::tanh(mu[k]) + e, -1.f, 1.f);
            }
          }
        }
        t1.forward(b.z2.data(), a2.data(), b.w.data(), B, ct1);
        t2.forward(b.z2.data(), a2.data(), b.w.data(), B, ct2);
        auto pick = policy::min_scalarised(ct1.q.data(), ct2.q.data(), b.w.data(), B, K);
        std::vector<float> y(static_cast<size_t>(B) * K);
        for (int i = 0; i < B; ++i) {
          const float* qt = (pick[i] ? ct2.q : ct1.q).data() + i * K;
          for (int k = 0; k < K; ++k)
            y[i * K + k] = b.r[i * K + k] +
                           static_cast<float>(cfg.gamma) * (1.f - b.done[i]) * (qt[k] - static_cast<float>(cfg.alpha) * logp[i]);
        }
        q1.forward(b.z.data(), b.a.data(), b.w.data(), B, c1);
        q2.forward(b.z.data(), b.a.data(), b.w.data(), B, c2);
        std::vector<float> d1(y.size()), d2(y.size());
        double l = 0;
        for (size_t i = 0; i < y.size(); ++i) {
          d1[i] = (c1.q[i] - y[i]) / (B * K);
          d2[i] = (c2.q[i] - y[i]) / (B * K);
          l += 0.5 * ((c1.q[i] - y[i]) * (c1.q[i] - y[i]) + (c2.q[i] - y[i]) * (c2.q[i] - y[i])) / (B * K);
          qmean += (c1.q[i] + c2.q[i]) / (2.0 * y.size());
        }
        lq += l;
        ++nq;
        q1.zero_grad();
        q2.zero_grad();
        q1.backward(c1, d1.data(), nullptr);
        q2.backward(c2, d2.data(), nullptr);
        policy::clip_grad_norm(q1.params(), 10.0);
        policy::clip_grad_norm(q2.params(), 10.0);
        o1.step(q1.params(), cfg.lr_critic);
        o2.step(q2.params(), cfg.lr_critic);
        q1.params().polyak_into(t1.params(), static_cast<float>(cfg.tau));
        q2.params().polyak_into(t2.params(), static_cast<float>(cfg.tau));

        // Actor: rare during the critic warm-up, then every policy_delay updates.
        bool in_warmup = cfg.warmup && updates < cfg.warmup_updates;
        if (updates % (in_warmup ? cfg.warmup_actor_every : cfg.policy_delay) != 0) continue;
        double prog = total_updates > 0 ? std::min(1.0, double(updates) / total_updates) : 1.0;
        double beta = cfg.bc_reg ? cfg.bc_start + (cfg.bc_end - cfg.bc_start) * prog : 0.0;
        pol.head_forward(b.z.data(), b.w.data(), B, hc);
        std::vector<float> eps(static_cast<size_t>(B) * n), at(static_cast<size_t>(B) * n);
        for (int i = 0; i < B; ++i)
          for (int k = 0; k < n; ++k) {
            float e = static_cast<float>(urng.normal());
            eps[i * n + k] = e;
            at[i * n + k] = std::tanh(hc.mu[i * HA + k] + std::exp(log_std[k]) * e);
          }
        q1.forward(b.z.data(), at.data(), b.w.data(), B, c1);
        q2.forward(b.z.data(), at.data(), b.w.data(), B, c2);
        auto pk = policy::min_scalarised(c1.q.data(), c2.q.data(), b.w.data(), B, K);
        // Q term normalised by mean |w . Q| (detached, at least 1), as TD3+BC, so that the BC weight
        // means the same at any return scale.
        double qs = 0;
        for (int i = 0; i < B; ++i)
          for (int k = 0; k < K; ++k) qs += std::fabs(b.w[i * K + k] * 0.5 * (c1.q[i * K + k] + c2.q[i * K + k])) / B;
        qs = std::max(qs, 1.0);
        std::vector<float> dq1(static_cast<size_t>(B) * K, 0.f), dq2(dq1.size(), 0.f);
        double lp = 0;
        for (int i = 0; i < B; ++i)
          for (int k = 0; k < K; ++k) {
            float g = -b.w[i * K + k] / static_cast<float>(B * qs);
            if (cfg.variant == "gpi") {
              dq1[i * K + k] = 0.5f * g;
              dq2[i * K + k] = 0.5f * g;
              lp -= b.w[i * K + k] * 0.5 * (c1.q[i * K + k] + c2.q[i * K + k]) / (B * qs);
            } else {
              (pk[i] ? dq2 : dq1)[i * K + k] = g;
              lp -= b.w[i * K + k] * (pk[i] ? c2.q : c1.q)[i * K + k] / (B * qs);
            }
          }
        std::vector<float> da(static_cast<size_t>(B) * n, 0.f);
        q1.backward(c1, dq1.data(), da.data());
        q2.backward(c2, dq2.data(), da.data());  // critic grads are zeroed before their next step
        std::vector<float> dmu(static_cast<size_t>(B) * HA, 0.f), dmean(static_cast<size_t>(B) * HA, 0.f),
            dls(HA, 0.f);
        for (int i = 0; i < B; ++i)
          for (int k = 0; k < n; ++k) {
            float a = at[i * n + k], du = da[i * n + k] * (1 - a * a);
            dmu[i * HA + k] += du;
            dls[k] += du * std::exp(log_std[k]) * eps[i * n + k];
          }
        if (cfg.variant == "capql" && cfg.alpha > 0) {
          float g = static_cast<float>(cfg.alpha / (B * qs));
          for (int i = 0; i < B; ++i) {
            for (int k = 0; k < n; ++k) uu[k] = hc.mu[i * HA + k] + std::exp(log_std[k]) * eps[i * n + k];
            lp += g * policy::squashed_log_prob<float>(hc.mu.data() + i * HA, log_std, uu.data(), n);
            policy::squashed_rsample_log_prob_backward<float>(hc.mu.data() + i * HA, log_std, eps.data() + i * n, n, g,
                                                              dmu.data() + i * HA, dls.data());
          }
        }
        double bl = 0;
        if (beta > 0) {
          prior.head_forward(b.z.data(), b.w.data(), B, hp);
          for (size_t i = 0; i < dmean.size(); ++i) {
            double d = hc.mean[i] - hp.mean[i];
            bl += d * d / dmean.size();
            dmean[i] = static_cast<float>(2 * beta * d / dmean.size());
          }
        }
        lpi += lp;
        lbc += bl;
        ++npi;
        pol.zero_grad();
        pol.head_backward(hc, dmu.data(), dmean.data(), nullptr);
        float* gls = pol.params().grad() + ls;
        for (int k = 0; k < HA; ++k) gls[k] += dls[k];
        policy::clip_grad_norm(pol.params(), 1.0, Policy::kHeadPrefix);
        opt.step(pol.params(), cfg.lr_actor, Policy::kHeadPrefix);
        // keep the exploration noise in a sane range (CAPQL clamps log_std to [-20, 2])
        float* lsv = pol.params().data() + ls;
        for (int k = 0; k < HA; ++k) lsv[k] = std::clamp(lsv[k], -5.f, 0.f);
      }
    }
    auto t2c = std::chrono::steady_clock::now();
    state.log({{"step", it + 1},
               {"updates", updates},
               {"rollout_success", succ},
               {"return_efficiency", ret[0]},
               {"return_safety", ret[1]},
               {"critic_loss", nq ? lq / nq : 0.0},
               {"actor_loss", npi ? lpi / npi : 0.0},
               {"bc_loss", npi ? lbc / npi : 0.0},
               {"q_mean", nq ? qmean / nq : 0.0},
               {"buffer", rb.size},
               {"collect_s", std::chrono::duration<double>(t1c - t0).count()},
               {"update_s", std::chrono::duration<double>(t2c - t1c).count()},
               {"train_weights", support_set.size()},
               {"ccs_size", lsup.ccs().size()}});
    bar.tick(1, "success " + std::to_string(static_cast<int>(100 * succ)) + "%");
    if (it + 1 < cfg.iterations && ((it + 1) % 5 == 0 || (stop_at > 0 && it + 1 == stop_at))) save(it + 1);
    if (stop_at > 0 && it + 1 == stop_at && it + 1 < cfg.iterations) {
      bar.finish();
      throw TrainingStopped("stopped at iteration " + std::to_string(stop_at) + "; run again to resume");
    }
  }
  bar.finish();
  save(cfg.iterations);

  nlohmann::json manifest = {{"name", "sieve-policy"}, {"stage", "morl"}, {"init", cfg.init}, {"config", cfg.to_json()}};
  if (cfg.eval_episodes > 0) {
    eval::EvalGrid g;
    g.tasks = tasks;
    g.keep_ratios = {cfg.keep_ratio};
    g.preferences.clear();
    if (single_w >= 0)
      g.preferences.push_back(parse_preference_item(single_w > 0 ? "1,0" : "0,1"));
    else
      for (const char* word : {"precisely", "carefully", "balanced", "swiftly", "rapidly"})
        g.preferences.push_back(parse_preference_item(word));
    g.episodes = cfg.eval_episodes;
    g.workers = cfg.workers;
    g.exec_steps = cfg.exec_steps;
    auto rep = eval::evaluate_to_json(pol, tok, g, run_dir + "/eval.json", quiet);
    auto j = rep.to_json();
    write_file_atomic(run_dir + "/eval.md", rep.markdown());
    manifest["evaluation"] = {{"protocol", std::string(single_w >= 0 ? "eval_episodes per task at the trained weight"
                                                                      : "eval_episodes per task and preference word") +
                                               ", keep " +
                                               std::to_string(cfg.keep_ratio)},
                              {"cells", j["cells"]},
                              {"fronts", j["fronts"]}};
  }
  std::string final_path = run_dir + "/final.ckpt";
  policy::save_checkpoint(final_path, pol, tok, manifest.dump());
  return final_path;
}

}  // namespace sieve::learn
