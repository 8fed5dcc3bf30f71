// `sieve reproduce --quick|--recipe|--full --out REPORT_DIR`: regenerates the learning
// evidence into one folder by running the other subcommands of this binary in order. First the
// training recipe: models/default.json's, with each round of extras chosen on validation seeds
// instead of by hand (demonstrations -> BC across keep ratios -> fine-tune and polish, each on extra demonstrations of the tasks
// the policy fails on validation seeds -> replay GRPO, kept if it holds up on validation)
// and its test evaluation; --recipe stops there. --full goes on, the most telling evidence
// first: full-token GRPO from the same stage-I policy and both under perturbations (PARL-VLA
// Table 1), the five preference words, full-token and mismatched-budget updates (Fig. 3),
// fixed-budget GRPO (Table 3), expert relabelling, full-token BC and Table 1 for the stage-I
// recipe against it, BC at fixed budgets 0.3 / 0.4,
// multi-objective stage II (FiLM, concat, no BC, no warm-up, single-objective baselines), the
// remaining evaluation grids and the baselines' joined front, plots. report.md holds every
// table and each step's wall time, with the recipe's total. Each step writes a marker when it
// finishes; a rerun skips finished steps and resumes an interrupted training run from its
// checkpoint, so --full may span several sessions. --quick runs every step at toy size (a
// smoke test of the whole pipeline, minutes); its figures mean nothing.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "app/cli.h"
#include "common/binio.h"
#include "common/files.h"
#include "common/paths.h"
#include "eval/eval.h"
#include "learn/report.h"

namespace sieve::app {
namespace {

struct ReproduceArgs {
  bool quick = false, full = false, recipe = false, report = false;
  std::string out = "report";
  int workers = 2;
};

std::string self_exe() {
  char buf[4096];
  ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) throw std::runtime_error("cannot locate the sieve binary (/proc/self/exe)");
  buf[n] = 0;
  return buf;
}

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// CRC-32 of a file's bytes, in hex: enough to tell one config from another.
std::string crc32_hex(const std::string& bytes) {
  char buf[9];
  std::snprintf(buf, sizeof buf, "%08x", crc32_of(bytes.data(), bytes.size()));
  return buf;
}

class Pipeline {
 public:
  // A dry pipeline (--report) walks the steps without running or writing anything: it only
  // learns which of them have finished.
  Pipeline(std::string dir, bool quick, bool dry = false)
      : dir_(std::move(dir)), quick_(quick), dry_(dry), exe_(self_exe()) {
    if (dry_) return;
    make_dirs(dir_ + "/steps");
    make_dirs(dir_ + "/configs");
    make_dirs(dir_ + "/tables");
    make_dirs(dir_ + "/plots");
  }
  // The quoted arguments (and, if known, the wall time) a marker recorded. Markers are JSON
  // {"command", "args", "seconds"}; older ones hold only the command line as text, the quoted
  // binary first.
  std::string recorded_args(std::string text, double* seconds) const {
    try {
      auto j = nlohmann::json::parse(text);
      *seconds = j.value("seconds", -1.0);
      if (j.contains("args")) return j.at("args").get<std::string>();
      text = j.at("command").get<std::string>();
    } catch (const std::exception&) {  // plain text
    }
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
    size_t exe_end = text.rfind(quote(exe_), 0) == 0 ? quote(exe_).size() : text.find("' ") + 1;
    return exe_end <= text.size() ? text.substr(exe_end) : text;
  }
  // The config hashes a marker recorded; null for markers written before they were recorded.
  static nlohmann::json recorded_configs(const std::string& text) {
    try {
      auto j = nlohmann::json::parse(text);
      if (j.contains("configs")) return j["configs"];
    } catch (const std::exception&) {
    }
    return nullptr;
  }
  // Runs `sieve <args>` unless step `name` finished before. The step's output goes to
  // steps/<name>.log; its marker, steps/<name>.done, holds the command and its wall time.
  void step(const std::string& name, const std::vector<std::string>& args) {
    std::string marker = dir_ + "/steps/" + name + ".done";
    if (dry_) {
      double seconds = -1;
      const bool done = std::filesystem::exists(marker);
      if (done) recorded_args(read_file(marker), &seconds);
      timings_.push_back({name, seconds, done ? Status::earlier : Status::pending});
      return;
    }
    std::string quoted_args;
    for (const auto& a : args) quoted_args += " " + quote(a);
    // The configs this step reads: their contents count as arguments too.
    nlohmann::json configs = nlohmann::json::object();
    for (const auto& a : args)
      if (a.rfind(dir_ + "/configs/", 0) == 0) configs[a] = crc32_hex(read_file(a));
    if (std::filesystem::exists(marker)) {
      // A step finished with other arguments or another config (an older pipeline) must not
      // pass for this one.
      double seconds = -1;
      const std::string text = read_file(marker);
      std::string before = recorded_args(text, &seconds);
      nlohmann::json before_configs = recorded_configs(text);
      std::string why;
      if (before != quoted_args)
        why = "other arguments:\n  before:" + before + "\n  now:   " + quoted_args;
      else if (!before_configs.is_null() && before_configs != configs)
        why = "another config: " + before_configs.dump() + " then, " + configs.dump() + " now";
      if (!why.empty())
        throw std::runtime_error("step '" + name + "' finished earlier with " + why + "\nremove " + marker +
                                 " and that step's outputs to rerun it, or use a new --out folder");
      timings_.push_back({name, seconds, Status::earlier});
      std::printf("[skip] %s (done)\n", name.c_str());
      return;
    }
    std::string cmd = quote(exe_) + quoted_args;
    std::string log = dir_ + "/steps/" + name + ".log";
    std::printf("[run ] %s\n", name.c_str());
    std::fflush(stdout);
    auto t0 = std::chrono::steady_clock::now();
    int rc = std::system((cmd + " >> " + quote(log) + " 2>&1").c_str());
    if (rc != 0)
      throw std::runtime_error("step '" + name + "' failed (exit " + std::to_string(rc) + "); see " + log +
                               " — fix and rerun to resume");
    double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    timings_.push_back({name, seconds, Status::ran});
    std::printf("[done] %s in %.1f min\n", name.c_str(), seconds / 60);
    nlohmann::json m = {{"command", cmd}, {"args", quoted_args}, {"configs", configs}, {"seconds", seconds}};
    write_file_atomic(marker, m.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  }
  // Markers of steps that this pipeline does not have (an older pipeline's), for --report.
  std::vector<std::string> foreign_markers() const {
    std::vector<std::string> out;
    for (const auto& e : std::filesystem::directory_iterator(dir_ + "/steps")) {
      if (e.path().extension() != ".done") continue;
      std::string name = e.path().stem().string();
      if (std::none_of(timings_.begin(), timings_.end(), [&](const Timing& t) { return t.name == name; }))
        out.push_back(name);
    }
    std::sort(out.begin(), out.end());
    return out;
  }
  // Marks the steps run so far as the recipe (the report sums their time).
  void end_recipe() { recipe_steps_ = timings_.size(); }
  // The Markdown table of step times; steps whose time is unknown show "?".
  std::string timing_table() const {
    // A training step resumed after an interruption shows the time of its last attempt.
    std::string md = "| step | minutes | |\n|---|---|---|\n";
    double recipe = 0;
    size_t recipe_known = 0;
    char buf[64];
    size_t pending = 0;
    for (size_t i = 0; i < timings_.size(); ++i) {
      const auto& t = timings_[i];
      if (t.status == Status::pending)
        std::snprintf(buf, sizeof buf, "–");
      else if (t.seconds >= 0)
        std::snprintf(buf, sizeof buf, "%.1f", t.seconds / 60);
      else
        std::snprintf(buf, sizeof buf, "?");
      pending += t.status == Status::pending;
      const char* status = t.status == Status::ran ? "this run" : t.status == Status::earlier ? "earlier run" : "not run yet";
      md += "| " + t.name + " | " + buf + " | " + status + (i < recipe_steps_ ? ", recipe" : "") + " |\n";
      if (i < recipe_steps_ && t.seconds >= 0) {
        recipe += t.seconds;
        ++recipe_known;
      }
    }
    if (recipe_steps_ > 0) {
      std::snprintf(buf, sizeof buf, "%.1f", recipe / 60);
      std::string took = recipe_known == 0 ? std::string("an unknown time (no step time recorded)")
                         : recipe_known < recipe_steps_ ? std::string("at least ") + buf + " minutes"
                                                         : std::string(buf) + " minutes";
      md += "\nThe recipe (the first " + std::to_string(recipe_steps_) +
            " steps, ending with the validation of GRPO and its start) took " + took + ".\n";
    }
    if (pending > 0)
      md += "\n" + std::to_string(timings_.size() - pending) + " of " + std::to_string(timings_.size()) +
            " steps of `--full` have finished; `--full` runs the other " + std::to_string(pending) + ".\n";
    if (dry_) {
      auto foreign = foreign_markers();
      if (!foreign.empty()) {
        md += "\nFinished steps that this pipeline no longer has (an older version's):";
        for (const auto& f : foreign) md += " " + f;
        md += ".\n";
      }
    }
    return md;
  }
  // A config file derived from a default one with overrides, written into configs/.
  std::string config(const std::string& name, const std::string& base, const nlohmann::json& over) {
    if (dry_) return dir_ + "/configs/" + name + ".json";
    nlohmann::json j = nlohmann::json::parse(read_file(sieve_path(base)));
    for (auto it = over.begin(); it != over.end(); ++it) j[it.key()] = it.value();
    std::string path = dir_ + "/configs/" + name + ".json";
    write_file_atomic(path, j.dump(2) + "\n");
    return path;
  }
  const std::string& dir() const { return dir_; }
  bool quick() const { return quick_; }
  bool dry() const { return dry_; }

 private:
  enum class Status { ran, earlier, pending };  // run by this invocation, skipped as done, not run yet
  struct Timing {
    std::string name;
    double seconds;  // < 0: unknown
    Status status;
  };
  std::string dir_;
  bool quick_, dry_;
  std::string exe_;
  std::vector<Timing> timings_;
  size_t recipe_steps_ = 0;
};

// Every table of the run in one file, with the step times.
int write_report(const Pipeline& p, const std::string& mode) {
  const std::string R = p.dir(), T = R + "/tables/";
  std::string md = "# Sieve learning report (" + (p.quick() ? std::string("--quick: toy sizes, figures meaningless") : mode) +
                   ")\n\nEvery table below was written by `sieve eval` in this run; configs are in `configs/`, "
                   "training logs in `runs/*/metrics.jsonl`, plots in `plots/`, each step's output in `steps/`.\n";
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(T))
    if (e.path().extension() == ".md") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  const std::string comparisons = learn::comparison_markdown(R);
  if (!comparisons.empty()) md += "\n## The papers' comparisons, side by side\n\n" + comparisons;
  for (const auto& n : names) md += "\n## " + n + "\n\n" + read_file(T + n + ".md");
  md += "\n## Step times (wall clock)\n\n" + p.timing_table();
  write_file_atomic(R + "/report.md", md);
  std::printf("wrote %s/report.md (%zu tables)\n", R.c_str(), names.size());
  return 0;
}

int run_reproduce(const ReproduceArgs& a) {
  if (a.quick + a.full + a.recipe + a.report != 1)
    throw UsageError("choose one of --quick (smoke, minutes), --recipe (the shipped policy, about an hour), --full "
                     "(every table, hours) or --report (rewrite report.md from what a folder holds, running nothing)");
  if (a.report) {  // what a --full resumed over several sessions has measured so far
    if (!std::filesystem::is_directory(a.out + "/steps") || !std::filesystem::is_directory(a.out + "/tables"))
      throw UsageError("--report: '" + a.out + "' is not a reproduce folder (no steps/ and tables/)");
  }
  if (a.workers < 1) throw UsageError("--workers must be >= 1");
  // --report walks --full's steps dry: the same names and order, nothing run.
  Pipeline p(a.out, a.quick, a.report);
  const bool q = a.quick;
  const std::string R = p.dir(), W = std::to_string(a.workers);
  auto sz = [q](long quick, long full) { return std::to_string(q ? quick : full); };
  if (!a.report)
    std::printf("sieve reproduce %s into %s\n", q ? "--quick" : a.recipe ? "--recipe" : "--full", R.c_str());

  // The recipe first, so that its time is measured in one go. Its first steps are
  // models/default.json's commands exactly.
  // 1. Demonstrations, preference-labelled styles, training randomisation.
  p.step("demos", {"demos", "--suite", "all", "--episodes", sz(2, 40), "--seed", "100000", "--styles", "--randomize",
                   "--workers", W, "--out", R + "/data/demos"});
  p.step("demos2", {"demos", "--suite", "all", "--episodes", sz(2, 60), "--seed", "200000", "--styles", "--randomize",
                    "--workers", W, "--out", R + "/data/demos2"});
  const std::string demos = R + "/data/demos," + R + "/data/demos2";
  // 2. Stage I: BC across keep ratios.
  nlohmann::json bc_over = {{"demos", demos}, {"eval_episodes", 0}, {"workers", a.workers}};
  if (q) bc_over["steps"] = 60;
  auto bc = p.config("bc", "configs/bc_default.json", bc_over);
  p.step("bc", {"train", "bc", "--config", bc, "--out", R + "/runs/bc", "--quiet"});
  // Two rounds of targeted extras, each chosen on the validation seeds (2000000.., held out
  // from training and from the test seeds): the tasks the policy solves in under 90 % of 30
  // episodes get 100 clean and 80 noise-injected (recovery) demonstrations, and the policy is
  // trained further on everything recorded so far: a 10 000-step fine-tune, then a
  // 3000-step polish at a third of its learning rate.
  auto validate = [&](const std::string& name, const std::string& model) {
    const std::string json = R + "/runs/" + name + "/validation.json";
    p.step("validate_" + name, {"eval", "--model", model, "--suite", "all", "--episodes", sz(1, 30), "--seed", "2000000",
                                "--keep", "0.5", "--workers", W, "--json", json});
    return json;
  };
  auto targeted = [&](const std::string& round, const std::string& report, const std::string& clean_seed,
                      const std::string& noisy_seed) {
    const std::string clean = R + "/data/" + round, noisy = R + "/data/" + round + "_noisy";
    p.step("demos_" + round, {"demos", "--weak-from", report, "--below", "0.9", "--episodes", sz(2, 100), "--seed",
                              clean_seed, "--workers", W, "--out", clean});
    p.step("demos_" + round + "_noisy", {"demos", "--weak-from", report, "--below", "0.9", "--episodes", sz(2, 80),
                                         "--seed", noisy_seed, "--noise", "0.3", "--noise-rho", "0.7", "--workers", W,
                                         "--out", noisy});
    return clean + "," + noisy;
  };
  const std::string ft_demos = demos + "," + targeted("weak1", validate("bc", R + "/runs/bc/final.ckpt"), "300000", "260000");
  nlohmann::json ft_over = {{"demos", ft_demos},
                            {"init", R + "/runs/bc/final.ckpt"}, {"eval_episodes", 0}, {"workers", a.workers}};
  if (q) ft_over["steps"] = 30;
  auto ft = p.config("bc_finetune", "configs/bc_finetune.json", ft_over);
  p.step("bc_finetune", {"train", "bc", "--config", ft, "--out", R + "/runs/bc_finetune", "--quiet"});
  const std::string po_demos =
      ft_demos + "," + targeted("weak2", validate("bc_finetune", R + "/runs/bc_finetune/final.ckpt"), "310000", "270000");
  nlohmann::json po_over = {{"demos", po_demos},
                            {"init", R + "/runs/bc_finetune/final.ckpt"}, {"eval_episodes", 0}, {"workers", a.workers}};
  if (q) po_over["steps"] = 20;
  auto po = p.config("bc_polish", "configs/bc_polish.json", po_over);
  p.step("bc_polish", {"train", "bc", "--config", po, "--out", R + "/runs/bc_polish", "--quiet"});
  const std::string stage1 = R + "/runs/bc_polish/final.ckpt";
  // 3. Pruning-aware GRPO with replay.
  nlohmann::json go = {{"init", stage1}, {"workers", a.workers}};
  if (q) go.update({{"iterations", 2}, {"groups_per_iter", 2}, {"group_size", 2}, {"minibatch", 16}});
  auto grpo = p.config("grpo", "configs/grpo_default.json", go);
  p.step("grpo_replay", {"train", "grpo", "--config", grpo, "--update", "replay", "--out", R + "/runs/grpo_replay", "--quiet"});
  const std::string grpo_final = R + "/runs/grpo_replay/final.ckpt";
  // GRPO's policy is shipped only if it does at least as well as its start on the validation
  // seeds: on this benchmark 60 iterations gain or lose a few points depending on the start.
  const std::string rl_json = validate("grpo_replay", grpo_final), bc_json = validate("bc_polish", stage1);
  // A dry walk before the gate has run names the steps as if GRPO were shipped.
  const bool gated = std::filesystem::exists(rl_json) && std::filesystem::exists(bc_json);
  const long rl = gated || !p.dry() ? eval::report_successes(rl_json) : 0;
  const long bc_only = gated || !p.dry() ? eval::report_successes(bc_json) : 0;
  const std::string shipped = rl >= bc_only ? grpo_final : stage1;
  if (!p.dry())
    write_file_atomic(R + "/tables/shipped_choice.md",
                    "Validation seeds (" + sz(1, 30) + " episodes per task from seed 2000000, keep 0.5): GRPO " +
                        std::to_string(rl) +
                        ", its start (the polished BC policy) " + std::to_string(bc_only) + " successes. Shipped: `" +
                        shipped + "`.\n");
  p.end_recipe();

  // Evaluation grids (seeds 1000000.., held out from every training seed).
  const std::string suite = q ? "drawer-close" : "all", T = R + "/tables/";
  auto eval = [&](const std::string& name, const std::string& model, std::vector<std::string> extra) {
    std::vector<std::string> args{"eval", "--model", model, "--suite", suite, "--episodes", sz(1, 50), "--workers", W,
                                  "--json", T + name + ".json"};
    args.insert(args.end(), extra.begin(), extra.end());
    p.step("eval_" + name, args);
  };
  // The test protocol of models/default.json: every task, keep 0.5, the balanced preference.
  eval("shipped", shipped, {"--keep", "0.5"});
  if (a.recipe) return write_report(p, "--recipe");  // (a dry walk goes on: it lists --full's steps)

  // The rest of the evidence, most telling first. Table 1: GRPO from the same stage-I policy
  // with every token (RLinf's full-token RL, PARL-VLA's baseline), against the shipped
  // pruning-aware GRPO, under perturbations.
  const std::string perturb = "none;light:3;background:3;layout:3";
  p.step("grpo_fixed_1.0", {"train", "grpo", "--config", grpo, "--fixed-keep", "1.0", "--out", R + "/runs/grpo_fixed_1.0",
                            "--quiet"});
  eval("robust_pruned", grpo_final, {"--keep", "0.5", "--perturb", perturb});
  eval("robust_rl_full_tokens", R + "/runs/grpo_fixed_1.0/final.ckpt", {"--keep", "1.0", "--perturb", perturb});
  eval("robust_rl_full_tokens_fastv", R + "/runs/grpo_fixed_1.0/final.ckpt",
       {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb});
  // MO-VLA Fig. 2: the shipped policy steered by the five words.
  const std::string words = "precisely;carefully;balanced;swiftly;rapidly";
  eval("preference_shipped", shipped, {"--keep", "0.5", "--preference", words});
  // Fig. 3: GRPO with full-token and mismatched-budget updates.
  for (std::string mode : {"full_tokens", "mismatch"})
    p.step("grpo_" + mode, {"train", "grpo", "--config", grpo, "--update", mode, "--out", R + "/runs/grpo_" + mode, "--quiet"});
  eval("update_full_tokens", R + "/runs/grpo_full_tokens/final.ckpt", {"--keep", "0.5"});
  eval("update_mismatch", R + "/runs/grpo_mismatch/final.ckpt", {"--keep", "0.5"});
  p.step("plot_kl", {"plot", "--metric", "approx_kl", "--title", "approximate KL per iteration", "--out",
                     R + "/plots/grpo_kl.png", R + "/runs/grpo_replay", R + "/runs/grpo_full_tokens",
                     R + "/runs/grpo_mismatch"});
  p.step("plot_grpo_success", {"plot", "--metric", "rollout_success", "--smooth", "5", "--title",
                               "GRPO rollout success (mean of the last 5 iterations)", "--out",
                               R + "/plots/grpo_success.png", R + "/runs/grpo_replay", R + "/runs/grpo_full_tokens",
                               R + "/runs/grpo_mismatch"});
  // Table 3: fixed-budget GRPO 0.3 / 0.4 against the spectrum curriculum.
  for (std::string k : {"0.3", "0.4"})
    p.step("grpo_fixed_" + k, {"train", "grpo", "--config", grpo, "--fixed-keep", k, "--out", R + "/runs/grpo_fixed_" + k, "--quiet"});
  eval("spectrum_replay", grpo_final, {"--keep", "0.3,0.4,0.5"});
  eval("fixed_0.3", R + "/runs/grpo_fixed_0.3/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  eval("fixed_0.4", R + "/runs/grpo_fixed_0.4/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  // Stage I ablation: expert relabelling rounds, which made the policy worse on this
  // benchmark (docs/learning.md).
  auto dg = p.config("dagger", "configs/bc_dagger.json",
                     {{"demos", demos}, {"init", R + "/runs/bc/final.ckpt"}, {"eval_episodes", 0},
                      {"workers", a.workers},
                      {"dagger", {{"rounds", q ? 1 : 4}, {"episodes_per_task", q ? 1 : 12},
                                  {"steps_per_round", q ? 30 : 2500}, {"beta", 0.3}, {"seed", 3000000}}}});
  p.step("dagger", {"train", "bc", "--config", dg, "--out", R + "/runs/dagger", "--quiet"});
  // The same two-step recipe at one fixed keep ratio: Table 3's fixed budgets (against the
  // spectrum's same two steps), and at 1.0, polished on stage I's data like stage I, the
  // full-token-trained policy of Table 1, whose comparison for the stage-I recipe follows at
  // once: pruning-aware (spectrum) training at keep 0.5 against the full-token-trained policy,
  // with every token and with evaluation-only pruning.
  const std::string full = R + "/runs/bc_fixed_1.0_polish/final.ckpt";
  for (std::string k : {"1.0", "0.3", "0.4"}) {
    p.step("bc_fixed_" + k, {"train", "bc", "--config", bc, "--fixed-keep", k, "--out", R + "/runs/bc_fixed_" + k, "--quiet"});
    p.step("bc_fixed_" + k + "_finetune", {"train", "bc", "--config", ft, "--init", R + "/runs/bc_fixed_" + k + "/final.ckpt",
                                           "--fixed-keep", k, "--out", R + "/runs/bc_fixed_" + k + "_finetune", "--quiet"});
    if (k != "1.0") continue;
    p.step("bc_fixed_1.0_polish", {"train", "bc", "--config", po, "--init", R + "/runs/bc_fixed_1.0_finetune/final.ckpt",
                                   "--fixed-keep", "1.0", "--out", R + "/runs/bc_fixed_1.0_polish", "--quiet"});
    eval("robust_full_trained", full, {"--keep", "1.0", "--perturb", perturb});
    eval("robust_stage1", stage1, {"--keep", "0.5", "--perturb", perturb});
    eval("robust_full_trained_fastv", full, {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb});
  }

  // 4. Multi-objective stage II on the stage-I backbone: FiLM, concat, no BC, no warm-up.
  // configs/morl_default.json holds the settings docs/learning.md measured (GPI-LS, BC weight
  // 10); each run's own end-of-run evaluation is left to the 50-episode grids below.
  nlohmann::json mo = {{"init", stage1}, {"workers", a.workers}, {"eval_episodes", q ? 1 : 0}};
  if (q) mo.update({{"iterations", 2}, {"episodes_per_iter", 4}, {"updates_per_iter", 20}, {"batch", 32},
                    {"warmup_updates", 20}, {"tasks", {"drawer-close", "button-press"}}});
  auto morl = p.config("morl", "configs/morl_default.json", mo);
  p.step("morl_film", {"train", "morl", "--config", morl, "--out", R + "/runs/morl_film", "--quiet"});
  p.step("morl_concat", {"train", "morl", "--config", morl, "--head", "concat", "--out", R + "/runs/morl_concat", "--quiet"});
  // concat's head starts fresh; a fresh FiLM head is its like-for-like comparison
  p.step("morl_film_fresh", {"train", "morl", "--config", morl, "--fresh-head", "--out", R + "/runs/morl_film_fresh", "--quiet"});
  p.step("morl_capql", {"train", "morl", "--config", morl, "--variant", "capql", "--out", R + "/runs/morl_capql", "--quiet"});
  p.step("morl_no_bc", {"train", "morl", "--config", morl, "--no-bc", "--out", R + "/runs/morl_no_bc", "--quiet"});
  p.step("morl_no_warmup", {"train", "morl", "--config", morl, "--no-warmup", "--out", R + "/runs/morl_no_warmup", "--quiet"});
  for (std::string w : {"efficiency", "safety"})  // the single-objective baselines
    p.step("morl_" + w, {"train", "morl", "--config", morl, "--weights", w, "--out", R + "/runs/morl_" + w, "--quiet"});

  // 5. Evaluation grids.
  if (shipped != stage1) eval("stage1", stage1, {"--keep", "0.5"});  // else eval_shipped is this row
  eval("stage1_before_finetune", R + "/runs/bc/final.ckpt", {"--keep", "0.5"});
  eval("stage1_before_polish", R + "/runs/bc_finetune/final.ckpt", {"--keep", "0.5"});
  eval("stage1_dagger", R + "/runs/dagger/final.ckpt", {"--keep", "0.5"});
  for (std::string k : {"0.3", "0.4", "1.0"})
    eval("bc_fixed_" + k, R + "/runs/bc_fixed_" + k + "_finetune/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  // their like-for-like spectrum counterpart: the same two steps with keep ratios U(0.25, 1)
  eval("spectrum_bc_finetune", R + "/runs/bc_finetune/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  eval("robust_full_tokens", grpo_final, {"--keep", "1.0", "--perturb", perturb});
  eval("robust_fastv", grpo_final, {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb});
  for (std::string m : {"film", "concat", "film_fresh", "capql", "no_bc", "no_warmup"})
    eval("preference_" + m, R + "/runs/morl_" + m + "/final.ckpt", {"--keep", "0.5", "--preference", words});
  // the one of GRPO's policy and its start that is not shipped (the shipped one ran above)
  if (shipped == stage1)
    eval("preference_grpo", grpo_final, {"--keep", "0.5", "--preference", words});
  else
    eval("preference_stage1", stage1, {"--keep", "0.5", "--preference", words});
  eval("single_efficiency", R + "/runs/morl_efficiency/final.ckpt", {"--keep", "0.5", "--preference", "1,0"});
  eval("single_safety", R + "/runs/morl_safety/final.ckpt", {"--keep", "0.5", "--preference", "0,1"});
  p.step("front_single_objective", {"front", T + "single_efficiency.json", T + "single_safety.json", "--json",
                                    T + "front_single_objective.json", "--markdown", T + "front_single_objective.md"});

  // 6. Training curves.
  p.step("plot_morl", {"plot", "--metric", "rollout_success", "--title", "stage II rollout success", "--out",
                       R + "/plots/morl_success.png", R + "/runs/morl_film", R + "/runs/morl_concat", R + "/runs/morl_capql",
                       R + "/runs/morl_no_bc", R + "/runs/morl_no_warmup"});

  return write_report(p, a.report ? "--report: the steps finished so far" : "--full");
}

CommandRegistrar reproduce_reg("reproduce", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<ReproduceArgs>();
  auto* s = root.add_subcommand("reproduce", "regenerate every learning table and plot into a report folder (resumable)");
  s->add_flag("--quick", a->quick, "every step at toy size: a smoke test of the pipeline (minutes)");
  s->add_flag("--recipe", a->recipe, "only the training recipe (extras chosen on validation seeds) and its test evaluation (about an hour)");
  s->add_flag("--full", a->full, "the recipe, every ablation and every table (hours; rerun to resume)");
  s->add_flag("--report", a->report, "rewrite report.md from the steps a folder has finished and list those still to run, running nothing");
  s->add_option("--out", a->out, "report folder")->capture_default_str();
  s->add_option("--workers", a->workers, "worker threads for rollouts and evaluation")->capture_default_str();
  return [a] { return run_reproduce(*a); };
});

}  // namespace
}  // namespace sieve::app
