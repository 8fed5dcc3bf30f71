// `sieve bench model`: forward and update timings over keep ratios, GEMM rates. See bench.h.
#include "policy/bench.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>

#include "policy/optim.h"
#include "policy/tokenizer.h"

namespace sieve::policy {
namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double cpu_s() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct Timing {
  double wall = 0;  // seconds per call, wall clock
  double cpu = 0;   // seconds per call, CPU time of the whole process (all threads)
};

// Per-call time: the best of 10 rounds, each repeating fn for min_seconds / 10 (at least 2
// calls). The minimum is the figure least disturbed by other work on a shared machine; the
// process CPU time is not inflated by waiting for a core at all (with one thread it is the
// compute cost itself).
template <typename F>
Timing time_it(F&& fn, double min_seconds) {
  fn();  // warm-up (allocations, caches)
  Timing best{1e30, 1e30};
  for (int round = 0; round < 10; ++round) {
    int n = 0;
    double t0 = now_s(), c0 = cpu_s(), t = t0;
    do {
      fn();
      ++n;
      t = now_s();
    } while (t - t0 < min_seconds / 10 || n < 2);
    double c = cpu_s();
    best.wall = std::min(best.wall, (t - t0) / n);
    best.cpu = std::min(best.cpu, (c - c0) / n);
  }
  return best;
}

}  // namespace

double bench_gemm(int n, int threads, double min_seconds) {
  int old = Eigen::nbThreads();
  Eigen::setNbThreads(threads);
  MatR<float> a = MatR<float>::Random(n, n), b = MatR<float>::Random(n, n), c(n, n);
  Timing tm = time_it([&] { c.noalias() = a * b; }, min_seconds);
  double s = threads == 1 ? std::min(tm.wall, tm.cpu) : tm.wall;
  Eigen::setNbThreads(old);
  volatile float sink = c(0, 0);
  (void)sink;
  return 2.0 * n * n * n / s / 1e9;
}

double bench_gemm_data_parallel(int n, int threads, double min_seconds) {
  // `threads` independent single-threaded GEMMs at once: how the model uses the cores.
  std::vector<MatR<float>> a(threads), b(threads), c(threads);
  for (int t = 0; t < threads; ++t) {
    a[t] = MatR<float>::Random(n, n);
    b[t] = MatR<float>::Random(n, n);
    c[t].resize(n, n);
  }
  Timing tm = time_it(
      [&] {
#pragma omp parallel num_threads(threads)
        {
          int t = omp_get_thread_num();
          c[t].noalias() = a[t] * b[t];
        }
      },
      min_seconds);
  return threads * 2.0 * n * n * n / tm.wall / 1e9;
}

ModelBenchResult bench_model(const ModelBenchOptions& opt, void (*log)(const std::string&)) {
  ModelBenchResult res;
  res.threads = opt.threads > 0 ? opt.threads : omp_get_max_threads();
  omp_set_num_threads(res.threads);
  Eigen::setNbThreads(res.threads);
  res.gemm_gflops_1t = bench_gemm(512, 1, opt.min_seconds);
  res.gemm_gflops_nt = bench_gemm(512, res.threads, opt.min_seconds);
  res.gemm_gflops_dp = bench_gemm_data_parallel(512, res.threads, opt.min_seconds);
  if (log) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "Eigen GEMM 512^3: %.1f GFLOP/s (1 thread), %.1f (%d threads, one GEMM), "
                  "%.1f (%d independent GEMMs)",
                  res.gemm_gflops_1t, res.gemm_gflops_nt, res.threads, res.gemm_gflops_dp,
                  res.threads);
    log(buf);
  }
  Policy policy(opt.config, opt.seed);
  res.num_params = policy.params().size();
  AdamW adam(policy.params());
  const PolicyConfig& c = opt.config;
  const int n_words = static_cast<int>(Tokenizer::split(opt.instruction_words).size());
  Rng rng(opt.seed + 7);
  for (int B : opt.batches) {
    PolicyBatch batch;
    batch.batch = B;
    batch.images_u8.resize(static_cast<size_t>(B) * c.num_views * c.image_size * c.image_size * 3);
    for (auto& p : batch.images_u8) p = static_cast<uint8_t>(rng.next_u64() & 255);
    for (int b = 0; b < B; ++b) {
      std::vector<int32_t> t;
      for (int i = 0; i < n_words; ++i)
        t.push_back(2 + static_cast<int32_t>(rng.next_u64() % (c.vocab_size - 2)));
      batch.tokens.push_back(t);
    }
    batch.state.resize(static_cast<size_t>(B) * c.state_dim);
    for (auto& s : batch.state) s = static_cast<float>(rng.uniform());
    batch.pref.resize(static_cast<size_t>(B) * c.pref_dim, 1.0f / c.pref_dim);
    for (double keep : opt.keeps) {
      PruneConfig pc;
      pc.keep_ratio = keep;
      pc.noise = true;
      pc.sigma = 0.01;
      pc.seed = 42;
      batch.prune = {pc};
      Activations<float> act;
      OutputGrad<float> g;
      g.d_mean.resize(static_cast<size_t>(B) * c.act_dim());
      for (auto& v : g.d_mean) v = static_cast<float>(rng.uniform() - 0.5);
      ModelBenchRow row;
      row.keep = keep;
      row.batch = B;
      row.kept = pc.resolve_k(c.num_visual());
      auto out = policy.forward(batch, act);
      row.seq_len = act.parts[0].seq_off[1] - act.parts[0].seq_off[0];
      double fwd_flops = act.flops;
      Timing tf = time_it([&] { policy.forward(batch, act); }, opt.min_seconds);
      Timing tu = time_it(
          [&] {
            policy.forward(batch, act);
            policy.backward(act, g);
          },
          opt.min_seconds);
      Timing ts = time_it(
          [&] {
            policy.zero_grad();
            policy.forward(batch, act);
            policy.backward(act, g);
            adam.step(policy.params(), 1e-6);
          },
          opt.min_seconds);
      row.forward_ms = 1e3 * tf.wall;
      row.update_ms = 1e3 * tu.wall;
      row.train_step_ms = 1e3 * ts.wall;
      row.forward_cpu_ms = 1e3 * tf.cpu;
      row.update_cpu_ms = 1e3 * tu.cpu;
      row.train_step_cpu_ms = 1e3 * ts.cpu;
      row.forward_gflop = fwd_flops / 1e9;
      row.update_gflop = 3.0 * fwd_flops / 1e9;
      row.forward_gflops = row.forward_gflop / (row.forward_ms / 1e3);
      row.update_gflops = row.update_gflop / (row.update_ms / 1e3);
      row.forward_gflops_per_cpu = row.forward_gflop / (row.forward_cpu_ms / 1e3);
      row.update_gflops_per_cpu = row.update_gflop / (row.update_cpu_ms / 1e3);
      if (log) {
        char buf[320];
        std::snprintf(buf, sizeof buf,
                      "batch %2d keep %.2f (k=%3d, T=%3d): forward %7.3f ms (%5.1f GFLOP/s) "
                      "update %8.3f ms (%5.1f GFLOP/s) step %8.3f ms | CPU: forward %7.3f ms "
                      "update %8.3f ms step %8.3f ms",
                      B, keep, row.kept, row.seq_len, row.forward_ms, row.forward_gflops,
                      row.update_ms, row.update_gflops, row.train_step_ms, row.forward_cpu_ms,
                      row.update_cpu_ms, row.train_step_cpu_ms);
        log(buf);
      }
      res.rows.push_back(row);
    }
  }
  return res;
}

}  // namespace sieve::policy
