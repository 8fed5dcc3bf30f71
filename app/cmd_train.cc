// `sieve train bc|grpo|morl --config F --out RUN_DIR`: the learners. Each run saves its
// config into the run folder, logs metrics as JSON lines and resumes after a kill.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <functional>

#include "app/cli.h"
#include "common/files.h"
#include "common/ranks.h"
#include "learn/bc.h"
#include "learn/config.h"
#include "learn/grpo.h"
#include "learn/morl.h"

namespace sieve::app {
namespace {

struct TrainArgs {
  std::string config, out, demos, init, update, variant, head, weights;
  bool no_bc = false, no_warmup = false, fresh_head = false;
  double fixed_keep = -1;
  long steps = -1, stop_at = -1;
  bool quiet = false;
};

// --fixed-keep takes a keep ratio in (0, 1]; 0 would mean "no tokens", not "off".
const CLI::Validator kKeepRatio(
    [](std::string& v) {
      char* end = nullptr;
      double x = std::strtod(v.c_str(), &end);
      bool ok = !v.empty() && end == v.c_str() + v.size() && x > 0 && x <= 1;
      return ok ? std::string() : "must be a keep ratio in (0, 1], got " + v;
    },
    "in (0, 1]");

// The --config file with its "base" chain resolved (learn/config.h); its errors are usage errors.
nlohmann::json load_config(const std::string& path) {
  if (path.empty()) return nlohmann::json::object();
  try {
    return learn::read_config_file(path);
  } catch (const std::exception& e) {
    throw UsageError(e.what());
  }
}

// A learner's config from JSON; its std::invalid_argument becomes a usage error (exit 2).
template <typename Config>
Config parse_config(const nlohmann::json& j) {
  try {
    return Config::from_json(j);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

// Runs a learner and prints where its result went: the final checkpoint, or the resumable
// last.ckpt when it stopped at --stop-at on purpose.
int train_and_report(const std::function<std::string()>& train, const std::string& out) {
  try {  // (under mpirun rank 0 alone writes, and says so)
    const std::string path = train();
    if (ranks::root()) std::printf("wrote %s\n", path.c_str());
  } catch (const learn::TrainingStopped& e) {
    if (ranks::root()) std::printf("%s (%s/last.ckpt)\n", e.what(), out.c_str());
  }
  return 0;
}

int run_bc(const TrainArgs& a) {
  nlohmann::json j = load_config(a.config);
  if (!a.demos.empty()) j["demos"] = a.demos;
  if (!a.init.empty()) j["init"] = a.init;
  if (a.steps > 0) j["steps"] = a.steps;
  if (a.fixed_keep > 0) j["keep_lo"] = j["keep_hi"] = a.fixed_keep;
  auto cfg = parse_config<learn::BcConfig>(j);
  if (cfg.demos.empty()) throw UsageError("no demonstrations: set \"demos\" in the config or pass --demos DIR");
  return train_and_report([&] { return learn::train_bc(cfg, a.out, a.quiet, a.stop_at); }, a.out);
}

int run_grpo(const TrainArgs& a) {
  nlohmann::json j = load_config(a.config);
  if (!a.init.empty()) j["init"] = a.init;
  if (a.steps > 0) j["iterations"] = a.steps;
  if (!a.update.empty()) j["update"] = a.update;
  if (a.fixed_keep > 0) j["fixed_keep"] = a.fixed_keep;
  auto cfg = parse_config<learn::GrpoConfig>(j);
  return train_and_report([&] { return learn::train_grpo(cfg, a.out, a.quiet, a.stop_at); }, a.out);
}

CommandRegistrar train_grpo_reg("train grpo", [](CLI::App& train) -> CommandFn {
  auto a = std::make_shared<TrainArgs>();
  auto* s = train.add_subcommand("grpo", "pruning-aware GRPO (PARL-VLA) from a stage-I checkpoint");
  s->add_option("--config", a->config, "JSON config (see configs/grpo_default.json)");
  s->add_option("--out", a->out, "run folder (resumed if it holds a run)")->required();
  s->add_option("--init", a->init, "initial checkpoint (overrides the config)");
  s->add_option("--iterations", a->steps, "iterations (overrides the config)");
  s->add_option("--update", a->update, "replay | full_tokens | mismatch (ablations)");
  s->add_option("--fixed-keep", a->fixed_keep, "fixed-budget training at this keep ratio")->check(kKeepRatio);
  s->add_option("--stop-at", a->stop_at, "save and stop after this iteration");
  s->add_flag("--quiet", a->quiet, "no progress output");
  return [a] { return run_grpo(*a); };
});

int run_morl(const TrainArgs& a) {
  nlohmann::json j = load_config(a.config);
  if (!a.init.empty()) j["init"] = a.init;
  if (a.steps > 0) j["iterations"] = a.steps;
  if (!a.variant.empty()) j["variant"] = a.variant;
  if (!a.head.empty()) j["head"] = a.head;
  if (!a.weights.empty()) j["weights"] = a.weights;
  if (a.no_bc) j["bc_reg"] = false;
  if (a.no_warmup) j["warmup"] = false;
  if (a.fresh_head) j["fresh_head"] = true;
  auto cfg = parse_config<learn::MorlConfig>(j);
  if (cfg.init.empty()) throw UsageError("no stage-I checkpoint: set \"init\" in the config or pass --init CKPT");
  return train_and_report([&] { return learn::train_morl(cfg, a.out, a.quiet, a.stop_at); }, a.out);
}

CommandRegistrar train_morl_reg("train morl", [](CLI::App& train) -> CommandFn {
  auto a = std::make_shared<TrainArgs>();
  auto* s = train.add_subcommand("morl", "multi-objective stage II (MO-VLA): preference-conditioned head, frozen backbone");
  s->add_option("--config", a->config, "JSON config (see configs/morl_default.json)");
  s->add_option("--out", a->out, "run folder (resumed if it holds a run)")->required();
  s->add_option("--init", a->init, "stage-I checkpoint (overrides the config)");
  s->add_option("--iterations", a->steps, "collect/update iterations (overrides the config)");
  s->add_option("--variant", a->variant, "capql or gpi")->check(CLI::IsMember({"capql", "gpi"}));
  s->add_option("--head", a->head, "film, or concat (the w/o-FiLM ablation)")->check(CLI::IsMember({"film", "concat"}));
  s->add_option("--weights", a->weights,
                 "auto, uniform, linear_support, or efficiency / safety (the single-objective baselines)")
      ->check(CLI::IsMember({"auto", "uniform", "linear_support", "efficiency", "safety"}));
  s->add_flag("--no-bc", a->no_bc, "ablation: no BC regularisation towards the stage-I head");
  s->add_flag("--no-warmup", a->no_warmup, "ablation: no critic warm-up");
  s->add_flag("--fresh-head", a->fresh_head, "start the head from a fresh initialisation (FiLM too), not from stage I");
  s->add_option("--stop-at", a->stop_at, "save and stop after this iteration");
  s->add_flag("--quiet", a->quiet, "no progress output");
  return [a] { return run_morl(*a); };
});

CommandRegistrar train_bc_reg("train bc", [](CLI::App& train) -> CommandFn {
  auto a = std::make_shared<TrainArgs>();
  auto* s = train.add_subcommand("bc", "stage I: behaviour cloning across keep ratios");
  s->add_option("--config", a->config, "JSON config (see configs/bc_default.json)");
  s->add_option("--out", a->out, "run folder (resumed if it holds a run)")->required();
  s->add_option("--demos", a->demos, "folder of .demo files, or several separated by commas (overrides the config)");
  s->add_option("--init", a->init, "start from this checkpoint (overrides the config)");
  s->add_option("--steps", a->steps, "optimiser steps (overrides the config)");
  s->add_option("--fixed-keep", a->fixed_keep,
                "fixed-budget training: every batch at this keep ratio (keep_lo = keep_hi; 1 = full tokens)")
      ->check(kKeepRatio);
  s->add_option("--stop-at", a->stop_at, "save and stop at this step (resume by running again)");
  s->add_flag("--quiet", a->quiet, "no progress output");
  return [a] { return run_bc(*a); };
});

}  // namespace
}  // namespace sieve::app
