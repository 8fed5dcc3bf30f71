// Keeps OpenMP (the policy's batch split and Eigen's GEMMs) to one thread on the calling
// thread for the guard's lifetime. Rollout and evaluation workers run one B=1 forward each
// on their own thread; letting each of them also fork OpenMP teams oversubscribes the cores
// (measured: B=1 forwards many times slower on a busy machine).
#pragma once
#include <omp.h>

#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "policy/tensor.h"
#include "sim/render_process.h"

namespace sieve::eval {

class SingleThreadOmp {
 public:
  SingleThreadOmp() : prev_(omp_get_max_threads()) { omp_set_num_threads(1); }
  ~SingleThreadOmp() { omp_set_num_threads(prev_); }
  SingleThreadOmp(const SingleThreadOmp&) = delete;
  SingleThreadOmp& operator=(const SingleThreadOmp&) = delete;

 private:
  int prev_;
};

// Runs `worker` on `workers` threads (the calling thread is one of them) and waits for all;
// rethrows the first exception a worker threw. Workers share their jobs through state the
// caller owns (e.g. an atomic job counter).
inline void run_workers(int workers, const std::function<void()>& worker) {
  std::exception_ptr error;
  std::mutex mu;
  auto guarded = [&] {
    try {
      worker();
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu);
      if (!error) error = std::current_exception();
    }
  };
  std::vector<std::thread> threads;
  // Workers other than the calling thread render in their own worker processes
  // (sim/render_process.h), so rollouts render in parallel.
  for (int w = 1; w < workers; ++w)
    threads.emplace_back([&guarded] {
      sim::RenderInWorkerProcess remote;
      guarded();
    });
  guarded();
  for (auto& t : threads) t.join();
  if (error) std::rethrow_exception(error);
}

// A seed derived from (a, b) for rollout streams.
inline uint64_t mix_seed(uint64_t a, uint64_t b) { return policy::splitmix64(a * 0x9E3779B97F4A7C15ull ^ b); }

}  // namespace sieve::eval
