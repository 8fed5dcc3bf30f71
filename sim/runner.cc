// Many episodes on N worker threads, each with its own Envs and Controller. See runner.h.
#include "sim/runner.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>
#include <utility>

#include "common/binio.h"
#include "common/pool_kind.h"
#include "sim/render_process.h"

namespace sieve::sim {
namespace {

// std::invalid_argument unless the spec's motion noise is valid.
void check_exec_noise(const EpisodeSpec& s) {
  if (!(s.exec_noise >= 0 && s.exec_noise_rho >= 0 && s.exec_noise_rho < 1))
    throw std::invalid_argument("exec_noise must be >= 0 and exec_noise_rho in [0, 1)");
  if (s.detour_steps < 0) throw std::invalid_argument("detour_steps must be >= 0");
  if (s.record_steps < 0) throw std::invalid_argument("record_steps must be >= 0");
}

// EpisodeSpec::exec_noise: the AR(1) process added to the executed xyz motion.
class MotionNoise {
 public:
  explicit MotionNoise(const EpisodeSpec& s)
      : sigma_(s.exec_noise), rho_(s.exec_noise_rho), rng_(s.seed * 0x9E3779B97F4A7C15ULL + 0xD1B54A32D192ED03ULL) {
    check_exec_noise(s);
    for (double& n : n_) n = sigma_ * gauss_(rng_);
  }
  // a with the current noise added (clipped to the action range); advances the process.
  Action apply(const Action& a) {
    if (sigma_ == 0) return a;
    Action out = a;
    const double innov = sigma_ * std::sqrt(1.0 - rho_ * rho_);
    for (int i = 0; i < 3; ++i) {
      out[i] = static_cast<float>(std::min(1.0, std::max(-1.0, a[i] + n_[i])));
      n_[i] = rho_ * n_[i] + innov * gauss_(rng_);
    }
    return out;
  }

 private:
  double sigma_, rho_;
  Rng rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};
  double n_[3];
};

// The Env an episode needs, as a cache key.
std::string env_key(const EpisodeSpec& s) {
  return s.task + "|" + s.perturb.to_string() + "|" + (s.train_randomize ? "r" : "-");
}

}  // namespace

EpisodeResult run_episode(Env& env, Controller& ctl, const EpisodeSpec& spec, bool record_all) {
  EpisodeResult res;
  res.spec = spec;
  const Observation* obs = &env.reset(spec.seed, spec.instruction);
  res.instruction = env.instruction();
  ctl.begin(env, spec);
  DemoEpisode& tr = res.trace;
  if (record_all) {
    tr.task = spec.task;
    tr.instruction = res.instruction;
    tr.perturbation = spec.perturb.to_string();
    tr.seed = spec.seed;
    tr.expert_speed = static_cast<float>(spec.expert.speed);
    tr.expert_smoothness = static_cast<float>(spec.expert.smoothness);
    tr.image_size = env.config().render ? env.config().image_size : 0;
  }
  MotionNoise noise(spec);
  while (!env.done()) {
    const bool record = record_all && (spec.record_steps == 0 || env.steps() < spec.record_steps);
    if (record) obs = &env.observe_images();  // every frame is kept, so none is left lazy
    Action a = ctl.act(env, *obs);
    Action detoured = a;
    if (env.steps() < spec.detour_steps) detoured[0] = -detoured[0];
    Action executed = noise.apply(detoured);
    if (record) {
      tr.front.insert(tr.front.end(), obs->front.begin(), obs->front.end());
      tr.wrist.insert(tr.wrist.end(), obs->wrist.begin(), obs->wrist.end());
      tr.state.insert(tr.state.end(), obs->state.begin(), obs->state.end());
    }
    StepResult r = env.step(executed);
    obs = &env.observation();
    for (int k = 0; k < kNumObjectives; ++k) res.returns[k] += r.vec_reward[k];
    res.reward_sum += r.reward;
    if (record) {
      for (int i = 0; i < 4; ++i) tr.action.push_back(std::min(1.f, std::max(-1.f, a[i])));
      tr.vec_reward.push_back(static_cast<float>(r.vec_reward[0]));
      tr.vec_reward.push_back(static_cast<float>(r.vec_reward[1]));
      tr.reward.push_back(static_cast<float>(r.reward));
      tr.step_success.push_back(r.success ? 1 : 0);
    }
  }
  res.success = env.succeeded();
  res.length = env.steps();
  tr.success = res.success;
  return res;
}

std::vector<EpisodeResult> run_episodes(const std::vector<EpisodeSpec>& specs,
                                        const ControllerFactory& make_controller,
                                        const RunOptions& opt) {
  std::vector<EpisodeResult> results(specs.size());
  std::atomic<size_t> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;
  std::mutex mu;
  auto worker = [&] {
    try {
      auto ctl = make_controller();
      std::map<std::string, std::unique_ptr<Env>> envs;
      while (!stop) {
        size_t i = next++;
        if (i >= specs.size()) break;
        const EpisodeSpec& s = specs[i];
        auto& env = envs[env_key(s)];
        if (!env) {
          EnvConfig cfg;
          cfg.image_size = opt.image_size;
          cfg.render = opt.render;
          cfg.lazy_images = opt.lazy_images;
          cfg.train_randomize = s.train_randomize;
          cfg.perturb = s.perturb;
          env = std::make_unique<Env>(s.task, cfg);
        }
        results[i] = run_episode(*env, *ctl, s, opt.record);
        if (opt.on_episode) {
          std::lock_guard<std::mutex> lock(mu);
          opt.on_episode(results[i]);
        }
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu);
      if (!error) error = std::current_exception();
      stop = true;
    }
  };
  int n = std::max(1, std::min<int>(opt.workers, static_cast<int>(specs.size())));
  if (n == 1) {
    worker();
  } else {
    std::vector<std::thread> threads;
    // The first worker renders in this process; each other one in its own worker process
    // (render_process.h), so their rendering runs in parallel.
    for (int t = 0; t < n; ++t)
      threads.emplace_back([&worker, t] {
        RenderInWorkerProcess remote(t > 0);
        worker();
      });
    for (auto& t : threads) t.join();
  }
  if (error) std::rethrow_exception(error);
  return results;
}

namespace {

constexpr char kSpecMagic[9] = "SIEVEXPJ";
constexpr char kResultMagic[9] = "SIEVEXPR";

// An expert episode job's request: the episode and the Env's options.
void put_expert_request(BinaryWriter& w, const EpisodeSpec& s, const RunOptions& opt) {
  w.put_string(s.task);
  w.put<uint64_t>(s.seed);
  w.put<int32_t>(s.instruction);
  w.put_string(s.perturb.to_string());
  w.put<uint8_t>(s.train_randomize ? 1 : 0);
  w.put<double>(s.expert.speed);
  w.put<double>(s.expert.smoothness);
  w.put<double>(s.exec_noise);
  w.put<double>(s.exec_noise_rho);
  w.put<int32_t>(s.detour_steps);
  w.put<int32_t>(s.record_steps);
  w.put<int32_t>(opt.image_size);
  w.put<uint8_t>(opt.render ? 1 : 0);
  w.put<uint8_t>(opt.lazy_images ? 1 : 0);
  w.put<uint8_t>(opt.record ? 1 : 0);
}

// The worker's side: one expert episode; its outcome, then its trace when recorded.
void serve_expert_episode(BinaryReader& r, BinaryWriter& w) {
  static std::map<std::string, std::unique_ptr<Env>> envs;
  EpisodeSpec s;
  s.task = r.get_string();
  s.seed = r.get<uint64_t>();
  s.instruction = r.get<int32_t>();
  s.perturb = Perturbation::parse(r.get_string());
  s.train_randomize = r.get<uint8_t>() != 0;
  s.expert.speed = r.get<double>();
  s.expert.smoothness = r.get<double>();
  s.exec_noise = r.get<double>();
  s.exec_noise_rho = r.get<double>();
  s.detour_steps = r.get<int32_t>();
  s.record_steps = r.get<int32_t>();
  EnvConfig cfg;
  cfg.image_size = r.get<int32_t>();
  cfg.render = r.get<uint8_t>() != 0;
  cfg.lazy_images = r.get<uint8_t>() != 0;
  const bool record = r.get<uint8_t>() != 0;
  cfg.train_randomize = s.train_randomize;
  cfg.perturb = s.perturb;
  auto& env = envs[env_key(s) + "|" + std::to_string(cfg.image_size) + (cfg.render ? "" : "|dark")];
  if (!env) env = std::make_unique<Env>(s.task, cfg);
  ExpertController ctl;
  const EpisodeResult res = run_episode(*env, ctl, s, record);
  w.put_string(res.instruction);
  w.put<uint8_t>(res.success ? 1 : 0);
  w.put<int32_t>(res.length);
  w.put(res.returns);
  w.put<double>(res.reward_sum);
  w.put<uint8_t>(record ? 1 : 0);
  if (record) put_demo_episode(w, res.trace);
}

const PoolJobKind expert_kind("expert_episode", kSpecMagic, kResultMagic, 1, serve_expert_episode);

}  // namespace

std::vector<EpisodeResult> run_expert_episodes(const std::vector<EpisodeSpec>& specs, const RunOptions& opt) {
  const int n = std::max(1, std::min<int>(opt.workers, static_cast<int>(specs.size())));
  if (n == 1 || !worker_processes_enabled())
    return run_episodes(specs, [] { return std::make_unique<ExpertController>(); }, opt);
  for (const auto& s : specs) check_exec_noise(s);  // before any worker starts: the same error as one worker's
  std::vector<PoolJob> jobs;
  jobs.reserve(specs.size());
  for (const auto& s : specs)
    jobs.push_back(expert_kind.job([&](BinaryWriter& w) { put_expert_request(w, s, opt); },
                                   "expert episode " + s.task + " seed " + std::to_string(s.seed)));
  std::vector<EpisodeResult> results(specs.size());
  WorkerPool pool(n);
  expert_kind.run(pool, jobs, [&](size_t i, BinaryReader& r) {
    EpisodeResult& res = results[i];
    res.spec = specs[i];
    res.instruction = r.get_string();
    res.success = r.get<uint8_t>() != 0;
    res.length = r.get<int32_t>();
    res.returns = r.get<std::array<double, kNumObjectives>>();
    res.reward_sum = r.get<double>();
    if (r.get<uint8_t>() != 0) res.trace = get_demo_episode(r);
    if (opt.on_episode) opt.on_episode(res);
  });
  return results;
}

}  // namespace sieve::sim
