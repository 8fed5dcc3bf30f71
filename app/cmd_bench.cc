// `sieve bench model`: timings of the policy at several keep ratios and batch sizes, its
// FLOP rate and the Eigen GEMM rate measured in the same run; prints a table and writes JSON.
// `bench` is a group: further benchmarks (e.g. `bench sim`) are nested subcommands added here.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "app/cli.h"
#include "common/files.h"
#include "policy/bench.h"
#include "policy/checkpoint.h"

namespace {

struct ModelArgs {
  std::string json_path;
  std::string save_weights;
  int threads = 0;
  double seconds = 1.0;
  std::vector<double> keeps = {1.0, 0.7, 0.5, 0.45, 0.3};
  std::vector<int> batches = {1, 32};
  sieve::policy::PolicyConfig cfg;
};

int run_bench_model(const ModelArgs& a) {
  using namespace sieve::policy;
  for (double k : a.keeps)
    if (!(k > 0 && k <= 1)) throw sieve::app::UsageError("--keep values must be in (0, 1]");
  for (int b : a.batches)
    if (b < 1) throw sieve::app::UsageError("--batch values must be >= 1");
  try {
    a.cfg.validate();
  } catch (const std::invalid_argument& e) {
    throw sieve::app::UsageError(e.what());
  }
  ModelBenchOptions opt;
  opt.config = a.cfg;
  opt.keeps = a.keeps;
  opt.batches = a.batches;
  opt.min_seconds = a.seconds;
  opt.threads = a.threads;
  if (!a.save_weights.empty()) {
    // The same weights for scripts/bench_model_torch.py.
    Policy p(a.cfg, opt.seed);
    Tokenizer tok;
    save_checkpoint(a.save_weights, p, tok, R"({"purpose":"bench model weights"})");
    spdlog::info("wrote the benchmark weights to {}", a.save_weights);
  }
  auto log = [](const std::string& s) { std::printf("%s\n", s.c_str()), std::fflush(stdout); };
  ModelBenchResult r = bench_model(opt, +log);
  nlohmann::json j;
  j["threads"] = r.threads;
  j["num_params"] = r.num_params;
  j["gemm_gflops_1thread"] = r.gemm_gflops_1t;
  j["gemm_gflops"] = r.gemm_gflops_nt;
  j["gemm_gflops_independent"] = r.gemm_gflops_dp;
  j["config"] = {{"d_model", a.cfg.d_model},
                 {"num_layers", a.cfg.num_layers},
                 {"num_heads", a.cfg.num_heads},
                 {"image_size", a.cfg.image_size},
                 {"patch_size", a.cfg.patch_size},
                 {"num_views", a.cfg.num_views},
                 {"chunk", a.cfg.chunk},
                 {"head_hidden1", a.cfg.head_hidden1},
                 {"head_hidden2", a.cfg.head_hidden2}};
  auto row_of = [&](double keep, int batch) -> const ModelBenchRow* {
    for (auto& row : r.rows)
      if (row.keep == keep && row.batch == batch) return &row;
    return nullptr;
  };
  for (auto& row : r.rows) {
    j["rows"].push_back({{"keep", row.keep},
                         {"batch", row.batch},
                         {"kept_tokens", row.kept},
                         {"seq_len", row.seq_len},
                         {"forward_ms", row.forward_ms},
                         {"update_ms", row.update_ms},
                         {"train_step_ms", row.train_step_ms},
                         {"forward_cpu_ms", row.forward_cpu_ms},
                         {"update_cpu_ms", row.update_cpu_ms},
                         {"train_step_cpu_ms", row.train_step_cpu_ms},
                         {"forward_gflops_per_cpu_s", row.forward_gflops_per_cpu},
                         {"update_gflops_per_cpu_s", row.update_gflops_per_cpu},
                         {"forward_gflop", row.forward_gflop},
                         {"update_gflop", row.update_gflop},
                         {"forward_gflops", row.forward_gflops},
                         {"update_gflops", row.update_gflops}});
  }
  // The headline ratios: the forward at keep 0.45 against full tokens (batch 1) and the
  // update likewise (batch 32), each where both rows were measured.
  nlohmann::json s;
  if (auto* f1 = row_of(1.0, 1), *f45 = row_of(0.45, 1); f1 && f45)
    s["forward_speedup_keep045_batch1"] = f1->forward_ms / f45->forward_ms;
  if (auto* u1 = row_of(1.0, 32), *u45 = row_of(0.45, 32); u1 && u45)
    s["update_speedup_keep045_batch32"] = u1->update_ms / u45->update_ms;
  if (auto* u1 = row_of(1.0, 32)) {
    double gemm = std::max(r.gemm_gflops_nt, r.gemm_gflops_dp);
    s["update_gflops_over_gemm_batch32_keep1"] = u1->update_gflops / gemm;
    s["forward_gflops_over_gemm_batch32_keep1"] = u1->forward_gflops / gemm;
    // per CPU-second against one core's GEMM rate: the compute efficiency itself
    s["update_gflops_per_cpu_over_gemm_1thread_batch32_keep1"] =
        u1->update_gflops_per_cpu / r.gemm_gflops_1t;
  }
  j["summary"] = s;
  std::printf("%s\n", s.dump(2).c_str());
  if (!a.json_path.empty()) {
    sieve::write_file_atomic(a.json_path, j.dump(2) + "\n");
    spdlog::info("wrote {}", a.json_path);
  }
  return 0;
}

sieve::app::CommandRegistrar reg("bench", [](CLI::App& root) -> sieve::app::CommandFn {
  auto* sub = root.add_subcommand("bench", "Benchmarks: programs that print figures and JSON");
  sub->require_subcommand(1);
  auto args = std::make_shared<ModelArgs>();
  auto* model = sub->add_subcommand("model", "Policy forward/update time over keep ratios");
  model->add_option("--json", args->json_path, "write the results as JSON to this file");
  model->add_option("--threads", args->threads, "OpenMP threads (0 = all cores)");
  model->add_option("--seconds", args->seconds, "minimum seconds per measurement");
  model->add_option("--keep", args->keeps, "keep ratios")->delimiter(',');
  model->add_option("--batch", args->batches, "batch sizes")->delimiter(',');
  model->add_option("--d-model", args->cfg.d_model, "model width");
  model->add_option("--layers", args->cfg.num_layers, "transformer layers");
  model->add_option("--heads", args->cfg.num_heads, "attention heads");
  model->add_option("--head-hidden1", args->cfg.head_hidden1, "action-head first width");
  model->add_option("--head-hidden2", args->cfg.head_hidden2, "action-head second width");
  model->add_option("--pref-embed", args->cfg.pref_embed, "preference-encoder width");
  model->add_option("--save-weights", args->save_weights,
                    "also write the benchmark's weights as a checkpoint (for the PyTorch script)");
  return [=]() -> int {
    if (model->parsed()) return run_bench_model(*args);
    return 2;
  };
});

}  // namespace
