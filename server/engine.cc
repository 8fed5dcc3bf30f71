// Inference engine: model loading, bounded queue, dynamic batching; see engine.h.
#include "server/engine.h"

#include <omp.h>
#include <openssl/evp.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "common/files.h"
#include "policy/checkpoint.h"
#include "policy/distribution.h"
#include "server/api_error.h"

namespace sieve::server {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

std::string stem(const std::string& path) {
  size_t s = path.find_last_of('/');
  std::string base = s == std::string::npos ? path : path.substr(s + 1);
  size_t d = base.rfind('.');
  return d == std::string::npos || d == 0 ? base : base.substr(0, d);
}

}  // namespace

std::string sha256_hex(const std::string& bytes) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  EVP_Digest(bytes.data(), bytes.size(), md, &n, EVP_sha256(), nullptr);
  static const char* hex = "0123456789abcdef";
  std::string out = "sha256:";
  for (unsigned i = 0; i < n; ++i) {
    out += hex[md[i] >> 4];
    out += hex[md[i] & 15];
  }
  return out;
}

ModelBundle load_model(const std::string& path) {
  std::string bytes = read_file(path);  // throws naming the file
  policy::Checkpoint ck = policy::load_checkpoint(path);
  ModelBundle m;
  m.policy = ck.make_policy();
  m.tokenizer = ck.tokenizer;
  m.metadata = ck.metadata;
  m.path = path;
  m.name = stem(path);
  m.hash = sha256_hex(bytes);
  m.trained = true;
  m.version = "unversioned";
  auto meta = nlohmann::json::parse(ck.metadata, nullptr, false);
  if (meta.is_object()) {
    if (meta.contains("name") && meta["name"].is_string()) m.name = meta["name"];
    if (meta.contains("version") && meta["version"].is_string()) m.version = meta["version"];
    if (meta.contains("trained") && meta["trained"].is_boolean()) m.trained = meta["trained"];
  }
  if (!m.trained && m.version == "unversioned") m.version = "untrained";
  // The manifest beside the checkpoint (models/default.json for the shipped policy, with its
  // 50-episode evaluation and run folder), read once here.
  m.manifest = m.metadata;
  std::filesystem::path file(path);
  try {
    std::string side = read_file((file.parent_path() / (file.stem().string() + ".json")).string());
    if (nlohmann::json::parse(side, nullptr, false).is_object()) m.manifest = std::move(side);
  } catch (const std::exception&) {
  }
  return m;
}

ModelBundle random_model(const policy::PolicyConfig& cfg, uint64_t seed,
                         const std::vector<std::string>& instructions) {
  ModelBundle m;
  m.tokenizer = policy::Tokenizer::build(instructions);
  policy::PolicyConfig c = cfg;
  c.vocab_size = std::max(c.vocab_size, m.tokenizer.size());
  m.policy = policy::Policy(c, seed);
  const auto& v = m.policy.params().values();
  m.hash = sha256_hex(std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float)));
  m.name = "sieve-random";
  m.version = "untrained-seed-" + std::to_string(seed);
  m.metadata = nlohmann::json{{"name", m.name}, {"version", m.version}, {"trained", false},
                              {"init_seed", seed}}
                   .dump();
  m.manifest = m.metadata;
  m.trained = false;
  return m;
}

Engine::Engine(ModelBundle model, EngineOptions opt, Metrics* metrics)
    : model_(std::move(model)), opt_(opt), metrics_(metrics) {
  if (opt_.workers < 1) opt_.workers = 1;
  if (opt_.max_batch < 1) opt_.max_batch = 1;
  if (!opt_.batching) opt_.max_batch = 1;
}

Engine::~Engine() { stop(); }

void Engine::start() {
  if (opt_.eigen_threads > 0) Eigen::setNbThreads(opt_.eigen_threads);
  // Worker 0 calibrates before serving: OpenMP keeps one spinning thread pool per thread that
  // enters a parallel region, so running the calibration on this thread would leave a second
  // pool competing with the worker's for the cores.
  std::promise<void> calibrated;
  auto done = calibrated.get_future();
  // OpenMP threads one batch is split over (batch_threads; 0: cores / workers). A split
  // batch waits at its barrier for the slowest thread, and a thread that waits for a core
  // stalls the whole batch (measured on the loaded 2-core machine, 16 clients: 1 worker
  // splitting over 2 threads 280-373 req/s at keep 1.0, unsplit 598-678; 2 workers with two
  // threads each 1878 req/s at keep 0.5, with one 2498).
  const int omp_threads = opt_.batch_threads > 0
                              ? opt_.batch_threads
                              : std::max(1, omp_get_max_threads() / opt_.workers);
  for (int i = 0; i < opt_.workers; ++i)
    workers_.emplace_back([this, i, &calibrated, omp_threads] {
      omp_set_num_threads(omp_threads);
      if (i == 0) {
        try {
          calibrate();
          calibrated.set_value();
        } catch (...) {
          calibrated.set_exception(std::current_exception());
          return;
        }
      }
      worker_loop(i);
    });
  try {
    done.get();
  } catch (...) {
    stop();
    throw;
  }
  ready_ = true;
}

void Engine::calibrate() {
  if (opt_.worker_nice > 0)
    setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), opt_.worker_nice);
  const auto& cfg = model_.policy.config();
  const int N = cfg.num_visual();
  InferInput in;
  in.images.assign(static_cast<size_t>(cfg.num_views) * cfg.image_size * cfg.image_size * 3, 128);
  in.tokens = model_.tokenizer.encode("open the drawer", cfg.max_instr_len);
  in.state.assign(cfg.state_dim, 0.f);
  in.pref.assign(cfg.pref_dim, 1.f / cfg.pref_dim);
  // Warm-up, then the median of 5 B=1 forwards at 9 budgets across [1, N].
  policy::Activations<float> act;
  std::vector<InferOutput> outs;
  std::vector<const InferInput*> ins{&in};
  in.prune.k = N;
  for (int w = 0; w < 3; ++w) compute(ins, act, outs);
  std::vector<std::pair<int, double>> table;
  for (int i = 0; i <= 8; ++i) {
    int k = std::max(1, N * i / 8);
    in.prune.k = k;
    double t[5];
    for (double& x : t) {
      auto t0 = Clock::now();
      compute(ins, act, outs);
      x = ms_since(t0);
    }
    std::sort(t, t + 5);
    if (table.empty() || table.back().first != k) table.push_back({k, t[2]});
  }
  // Waiting for a fuller batch longer than one full-token forward is never worth it: in
  // that time the batch at hand could have run (measured: a 2 ms wait made batching 0.7x
  // slower than none for a 0.35 ms forward).
  wait_us_ = std::min<double>(opt_.max_wait_us, 1000.0 * table.back().second);
  std::lock_guard<std::mutex> lk(timing_mu_);
  timing_ = std::move(table);
}

std::future<InferOutput> Engine::submit(InferInput in) {
  if (!ready_ || stopping_) throw api_error(503, "the model is not ready", 1);
  Job j{std::move(in), {}, Clock::now()};
  auto fut = j.promise.get_future();
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (queue_.size() >= opt_.queue_capacity) {
      if (metrics_) metrics_->event("queue_full");
      throw api_error(429, "the inference queue is full (" + std::to_string(opt_.queue_capacity) +
                               " pending); retry shortly", 1);
    }
    queue_.push_back(std::move(j));
  }
  cv_.notify_one();
  return fut;
}

InferOutput Engine::run_direct(const InferInput& in) const {
  // Reused across calls on this thread, as a worker reuses its own: no per-call allocation.
  thread_local policy::Activations<float> act;
  std::vector<InferOutput> outs;
  auto t0 = Clock::now();
  compute({&in}, act, outs);
  outs[0].forward_ms = ms_since(t0);
  return outs[0];
}

std::vector<InferOutput> Engine::run_direct(const std::vector<InferInput>& ins) const {
  thread_local policy::Activations<float> act;
  std::vector<InferOutput> outs;
  std::vector<const InferInput*> ptrs;
  for (auto& in : ins) ptrs.push_back(&in);
  auto t0 = Clock::now();
  compute(ptrs, act, outs);
  double ms = ms_since(t0);
  for (auto& o : outs) {
    o.forward_ms = ms;
    o.batch_size = static_cast<int>(ins.size());
  }
  return outs;
}

void Engine::hold(bool on) {
  {
    std::lock_guard<std::mutex> lk(mu_);
    held_ = on;
  }
  cv_.notify_all();
}

void Engine::stop() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    held_ = false;
  }
  stopping_ = true;
  cv_.notify_all();
  for (auto& w : workers_)
    if (w.joinable()) w.join();
  workers_.clear();
  ready_ = false;
}

size_t Engine::queue_depth() const {
  std::lock_guard<std::mutex> lk(mu_);
  return queue_.size();
}

std::vector<std::pair<int, double>> Engine::timing_table() const {
  std::lock_guard<std::mutex> lk(timing_mu_);
  return timing_;
}

void Engine::record_overhead(double ms) {
  std::lock_guard<std::mutex> lk(timing_mu_);
  overhead_ms_ = 0.9 * overhead_ms_ + 0.1 * std::clamp(ms, 0.0, 1000.0);
}

int Engine::choose_k(double budget_ms, int max_k, bool* met) const {
  std::lock_guard<std::mutex> lk(timing_mu_);
  int best = -1;
  // Linear interpolation between calibrated points; the table is ascending in k.
  for (size_t i = 0; i < timing_.size(); ++i) {
    auto [k0, t0] = timing_[i];
    if (k0 > max_k) break;
    if (t0 + overhead_ms_ <= budget_ms) best = k0;
    if (i + 1 < timing_.size()) {
      auto [k1, t1] = timing_[i + 1];
      int hi = std::min(k1 - 1, max_k);
      for (int k = hi; k > k0; --k) {
        double t = t0 + (t1 - t0) * double(k - k0) / double(k1 - k0);
        if (t + overhead_ms_ <= budget_ms) {
          best = std::max(best, k);
          break;
        }
      }
    }
  }
  if (met) *met = best >= 1;
  return best >= 1 ? best : 1;
}

void Engine::update_timing(int k, double ms) {
  std::lock_guard<std::mutex> lk(timing_mu_);
  if (timing_.empty()) return;
  auto it = std::min_element(timing_.begin(), timing_.end(), [k](auto& a, auto& b) {
    return std::abs(a.first - k) < std::abs(b.first - k);
  });
  if (it->first == k) it->second = 0.9 * it->second + 0.1 * ms;
}

void Engine::worker_loop(int index) {
  // Lower this thread's priority (Linux nice is per thread; OpenMP threads it spawns inherit it).
  if (opt_.worker_nice > 0 && index != 0)
    setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), opt_.worker_nice);
  policy::Activations<float> act;
  std::vector<Job> jobs;
  while (true) {
    jobs.clear();
    {
      std::unique_lock<std::mutex> lk(mu_);
      cv_.wait(lk, [&] { return stopping_ || (!queue_.empty() && !held_); });
      if (queue_.empty()) return;  // stopping and drained
      auto take = [&] {
        while (!queue_.empty() && static_cast<int>(jobs.size()) < opt_.max_batch) {
          jobs.push_back(std::move(queue_.front()));
          queue_.pop_front();
        }
      };
      take();
      // Continuous batching: a free worker runs whatever is queued now; requests arriving
      // during that forward make up the next batch. It waits for more (up to the bound)
      // only while another worker's forward is in flight, i.e. when running now would not
      // use an otherwise idle model. With one worker it never waits.
      auto deadline = Clock::now() + std::chrono::microseconds(static_cast<int64_t>(wait_us_.load()));
      while (static_cast<int>(jobs.size()) < opt_.max_batch && busy_.load() > 0 &&
             incoming_.load() > 0 && !stopping_) {
        if (cv_.wait_until(lk, deadline) == std::cv_status::timeout) {
          take();
          break;
        }
        take();
      }
      ++busy_;
    }
    run_batch(jobs, act);
    --busy_;
  }
}

void Engine::run_batch(std::vector<Job>& jobs, policy::Activations<float>& act) const {
  std::vector<const InferInput*> ins;
  for (auto& j : jobs) ins.push_back(&j.in);
  auto start = Clock::now();
  std::vector<InferOutput> outs;
  try {
    compute(ins, act, outs);
  } catch (...) {
    if (metrics_) metrics_->event("inference_errors");
    for (auto& j : jobs) j.promise.set_exception(std::current_exception());
    return;
  }
  double fwd = ms_since(start);
  if (jobs.size() == 1) const_cast<Engine*>(this)->update_timing(outs[0].k, fwd);
  if (metrics_) metrics_->batch(static_cast<int>(jobs.size()));
  for (size_t i = 0; i < jobs.size(); ++i) {
    outs[i].forward_ms = fwd;
    outs[i].queue_ms =
        std::chrono::duration<double, std::milli>(start - jobs[i].enqueued).count();
    outs[i].batch_size = static_cast<int>(jobs.size());
    jobs[i].promise.set_value(std::move(outs[i]));
  }
}

void Engine::compute(const std::vector<const InferInput*>& ins, policy::Activations<float>& act,
                     std::vector<InferOutput>& outs) const {
  const auto& cfg = model_.policy.config();
  const int B = static_cast<int>(ins.size());
  policy::PolicyBatch b;
  b.batch = B;
  const size_t img = static_cast<size_t>(cfg.num_views) * cfg.image_size * cfg.image_size * 3;
  b.images_u8.reserve(img * B);
  for (auto* in : ins) {
    b.images_u8.insert(b.images_u8.end(), in->images.begin(), in->images.end());
    b.tokens.push_back(in->tokens);
    b.state.insert(b.state.end(), in->state.begin(), in->state.end());
    b.pref.insert(b.pref.end(), in->pref.begin(), in->pref.end());
    b.prune.push_back(in->prune);
  }
  auto out = model_.policy.forward(b, act);
  const int n = cfg.act_dim();
  outs.assign(B, {});
  for (int i = 0; i < B; ++i) {
    InferOutput& o = outs[i];
    o.mean.assign(out.mean.begin() + i * n, out.mean.begin() + (i + 1) * n);
    if (ins[i]->deterministic) {
      o.actions = o.mean;
    } else {
      policy::Rng rng(ins[i]->seed);
      std::vector<float> u(n);
      o.actions.resize(n);
      policy::squashed_sample(out.mu.data() + i * n, out.log_std.data(), n, rng, u.data(),
                              o.actions.data());
      o.log_prob = policy::squashed_log_prob(out.mu.data() + i * n, out.log_std.data(), u.data(), n);
    }
    o.kept = out.kept[i];
    o.scores = out.scores[i];
    o.k = static_cast<int>(o.kept.size());
  }
}

}  // namespace sieve::server
