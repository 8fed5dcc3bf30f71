// The inference engine behind the HTTP layer: the loaded model, a bounded request queue
// and dedicated inference workers that batch concurrent requests continuously: a worker
// that becomes free runs everything queued (up to max_batch) at once, so a lone request
// never waits and requests that arrive during a forward form the next batch. A worker
// waits (at most max_wait_us) for more only while another worker's forward is in flight.
// HTTP threads only submit and wait on a future, so health and metrics never queue behind
// the model.
//
// Thread-safety: every public method may be called from any thread once start() returned;
// model() is immutable after construction.
#pragma once
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <future>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "policy/policy.h"
#include "policy/tokenizer.h"
#include "server/metrics.h"

namespace sieve::server {

// A loaded policy and what /v1/model says about it.
struct ModelBundle {
  policy::Policy policy{policy::PolicyConfig{}};
  policy::Tokenizer tokenizer;
  std::string metadata;  // the checkpoint's metadata string (a JSON manifest by convention)
  std::string manifest;  // <name>.json beside the checkpoint when it is a JSON object, else metadata
  std::string path;      // checkpoint path, or "" for a random initialisation
  std::string name;      // e.g. "sieve-default"
  std::string version;   // from the manifest's "version", else "untrained" / "unversioned"
  std::string hash;      // "sha256:<hex>" of the checkpoint file (or of the random weights)
  bool trained = false;  // false for --init-random
};

// Loads a checkpoint (std::runtime_error with the file name on any problem).
ModelBundle load_model(const std::string& path);
// A freshly initialised policy with a tokenizer over `instructions` (demos and tests).
ModelBundle random_model(const policy::PolicyConfig& cfg, uint64_t seed,
                         const std::vector<std::string>& instructions);
// "sha256:<hex>" of a byte string.
std::string sha256_hex(const std::string& bytes);

struct EngineOptions {
  int workers = 1;            // inference threads (the way to use several cores)
  int batch_threads = 1;      // OpenMP threads one batch is split over (0: cores / workers);
                              // 1 by default: split batches stall on a shared machine
  int max_batch = 16;         // requests per model execution
  int max_wait_us = 2000;     // longest wait for more requests while another worker's forward
                              // runs and requests are being decoded (capped at the measured
                              // full-token forward time); never with one worker
  size_t queue_capacity = 256;  // pending requests before 429
  bool batching = true;       // false: one request per execution
  // Threads inside one Eigen GEMM (process-wide, set by start(); 0 leaves Eigen's default).
  // 1 by default: parallelism comes from splitting a batch across OpenMP threads, and
  // intra-GEMM barriers on a busy 2-core machine made a B=1 forward ~60x slower (measured).
  int eigen_threads = 1;
  int worker_nice = 0;        // > 0: lower the inference threads' priority below HTTP threads
};

// One observation, already decoded and validated against the model's shapes.
struct InferInput {
  std::vector<uint8_t> images;  // (views, S, S, 3) RGB
  std::vector<int32_t> tokens;  // instruction ids (truncated to max_instr_len)
  std::vector<float> state;     // (state_dim)
  std::vector<float> pref;      // (pref_dim), sums to 1
  policy::PruneConfig prune;    // keep_ratio or k; noise off unless asked
  bool deterministic = true;    // true: the mean action; false: a squashed-Gaussian sample
  uint64_t seed = 0;            // sampling seed (and pruning-noise seed)
};

struct InferOutput {
  std::vector<float> actions;  // (H*A) the returned chunk: mean or sample
  std::vector<float> mean;     // (H*A) tanh(mu)
  std::optional<double> log_prob;  // sampled only: log pi(actions)
  std::vector<int> kept;       // kept visual token indices, ascending, in [0, N)
  std::vector<float> scores;   // (N) relevance scores
  int k = 0;
  double queue_ms = 0, forward_ms = 0;
  int batch_size = 1;
};

class Engine {
 public:
  Engine(ModelBundle model, EngineOptions opt, Metrics* metrics = nullptr);
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // Starts the workers; the first runs the warm-up and latency calibration (forwards at
  // several k) before serving. Returns once calibrated, with the engine ready. Call once.
  void start();
  bool ready() const { return ready_.load(); }

  // Queues one request. Throws ApiError 503 if not ready or stopping, 429 if the queue is full.
  std::future<InferOutput> submit(InferInput in);
  // The same computation on the calling thread, bypassing the queue (benchmarks, tests).
  InferOutput run_direct(const InferInput& in) const;
  // Several inputs as one model execution on the calling thread, as a worker runs a batch.
  std::vector<InferOutput> run_direct(const std::vector<InferInput>& ins) const;

  // Rejects new requests, lets queued ones finish, joins the workers. Idempotent.
  void stop();
  // hold(true): workers start no new batch (requests still queue, up to the capacity);
  // hold(false) lets them run again. For tests of the queue and for maintenance.
  void hold(bool on);

  // Decoding requests announce themselves, so that a batch may wait for them (see top).
  struct Incoming {
    explicit Incoming(Engine& e) : e_(e) { ++e_.incoming_; }
    ~Incoming() { --e_.incoming_; }
    Engine& e_;
  };

  const ModelBundle& model() const { return model_; }
  const EngineOptions& options() const { return opt_; }
  size_t queue_depth() const;
  int busy_workers() const { return busy_.load(); }
  // Measured B=1 forward time (ms) per k, ascending k, from calibration and live updates.
  std::vector<std::pair<int, double>> timing_table() const;
  // Largest k whose predicted latency (forward + measured overhead) is <= budget_ms, capped
  // at max_k; 1 with *met = false if none meets it.
  int choose_k(double budget_ms, int max_k, bool* met) const;
  // Measured non-forward server time per request (decode, queueing at low load), in ms.
  void record_overhead(double ms);

 private:
  struct Job {
    InferInput in;
    std::promise<InferOutput> promise;
    std::chrono::steady_clock::time_point enqueued;
  };
  void calibrate();
  void worker_loop(int index);
  void run_batch(std::vector<Job>& jobs, policy::Activations<float>& act) const;
  void compute(const std::vector<const InferInput*>& ins, policy::Activations<float>& act,
               std::vector<InferOutput>& outs) const;
  void update_timing(int k, double ms);

  ModelBundle model_;
  EngineOptions opt_;
  Metrics* metrics_;
  std::atomic<bool> ready_{false}, stopping_{false};
  bool held_ = false;  // guarded by mu_
  std::atomic<int> incoming_{0}, busy_{0};
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Job> queue_;
  std::vector<std::thread> workers_;
  mutable std::mutex timing_mu_;
  std::vector<std::pair<int, double>> timing_;  // (k, ms)
  double overhead_ms_ = 0.3;
  std::atomic<double> wait_us_{0};  // min(max_wait_us, measured full-token B=1 forward), set by calibrate()
};

}  // namespace sieve::server
