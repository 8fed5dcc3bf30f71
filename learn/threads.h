// Keeps OpenMP (the policy's batch split and Eigen's GEMMs) to one thread on the calling
// thread for the guard's lifetime. Rollout and evaluation workers run one B=1 forward each
// on their own thread; letting each of them also fork OpenMP teams oversubscribes the cores
// (measured: B=1 forwards many times slower on a busy machine).
#pragma once
#include <omp.h>

namespace sieve::learn {

class SingleThreadOmp {
 public:
  SingleThreadOmp() : prev_(omp_get_max_threads()) { omp_set_num_threads(1); }
  ~SingleThreadOmp() { omp_set_num_threads(prev_); }
  SingleThreadOmp(const SingleThreadOmp&) = delete;
  SingleThreadOmp& operator=(const SingleThreadOmp&) = delete;

 private:
  int prev_;
};

}  // namespace sieve::learn
