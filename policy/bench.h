// `sieve bench model`: forward and update timings of the policy over keep ratios and batch
// sizes, the model's matmul FLOP rate, and Eigen's GEMM rate measured in the same run.
// A program's measurement, not a test: figures depend on the machine.
#pragma once
#include <string>
#include <vector>

#include "policy/policy.h"

namespace sieve::policy {

struct ModelBenchOptions {
  PolicyConfig config;
  std::vector<double> keeps = {1.0, 0.7, 0.5, 0.45, 0.3};
  std::vector<int> batches = {1, 32};
  double min_seconds = 1.0;  // per measurement: best of 10 rounds of min_seconds / 10
  int threads = 0;           // OpenMP threads; 0 = all available
  std::string instruction_words = "open the drawer carefully";  // token count is what matters
  uint64_t seed = 1;
};

struct ModelBenchRow {
  double keep = 1;
  int batch = 1;
  int kept = 0;     // visual tokens kept per sample
  int seq_len = 0;  // transformer sequence length per sample
  double forward_ms = 0;
  double update_ms = 0;       // forward + backward
  double train_step_ms = 0;   // forward + backward + AdamW step
  double forward_gflop = 0;   // matmul GFLOP per forward
  double update_gflop = 0;    // matmul GFLOP per forward + backward (backward ~ 2x forward)
  double forward_gflops = 0;  // achieved rates (wall clock)
  double update_gflops = 0;
  // The same per call in process CPU time (all threads): unaffected by waiting for a core.
  double forward_cpu_ms = 0;
  double update_cpu_ms = 0;
  double train_step_cpu_ms = 0;
  double forward_gflops_per_cpu = 0;  // GFLOP per CPU-second
  double update_gflops_per_cpu = 0;
};

struct ModelBenchResult {
  int threads = 1;
  size_t num_params = 0;
  double gemm_gflops_1t = 0;  // Eigen float GEMM, 512^3, one thread (best of wall / CPU time)
  double gemm_gflops_nt = 0;  // same with `threads` threads on one GEMM (Eigen's own split)
  double gemm_gflops_dp = 0;  // `threads` independent one-thread GEMMs at once (the model's way)
  std::vector<ModelBenchRow> rows;
};

// Runs the benchmark; `log` (if set) receives a line per measurement as it finishes.
ModelBenchResult bench_model(const ModelBenchOptions& opt,
                             void (*log)(const std::string&) = nullptr);
// Eigen float GEMM rate (n x n x n) in GFLOP/s with `threads` threads.
double bench_gemm(int n, int threads, double min_seconds);
// Aggregate rate of `threads` independent single-threaded n^3 GEMMs run at once.
double bench_gemm_data_parallel(int n, int threads, double min_seconds);

}  // namespace sieve::policy
