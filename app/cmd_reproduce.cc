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
#include "learn/config.h"
#include "learn/report.h"

namespace sieve::app {
namespace {

struct ReproduceArgs {
  bool quick = false, full = false, recipe = false, report = false;
  std::string out = "report";
  int workers = 2;
  uint64_t seed = 0;  // the draw: 0 is the shipped lineage's seeds
  std::string launch;  // e.g. "mpirun -np 4 --hostfile H": the prefix of every step that deals work to ranks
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
  Pipeline(std::string dir, bool quick, bool dry = false, std::string launch = "")
      : dir_(std::move(dir)), quick_(quick), dry_(dry), exe_(self_exe()), launch_(std::move(launch)) {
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
    // The commands that deal their work to ranks run under the launcher; the marker records
    // the arguments alone, so a run resumes with another launcher, another rank count or none.
    std::string cmd = quote(exe_) + quoted_args;
    if (!launch_.empty() && rank_aware(args)) cmd = launch_ + " " + cmd;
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
  // Whether `sieve <args>` deals its work to ranks under mpirun (app/main.cc's list).
  static bool rank_aware(const std::vector<std::string>& args) {
    if (args.empty()) return false;
    if (args[0] == "eval" || args[0] == "demos") return true;
    return args[0] == "train" && args.size() > 1 && (args[1] == "bc" || args[1] == "grpo" || args[1] == "morl");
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
    nlohmann::json j = learn::read_config_file(sieve_path(base));  // its "base" chain resolved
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
  std::string launch_;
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

// The steps of one reproduce run, in the order they run. What later steps read (configs,
// checkpoints, the shipped choice) is kept as members; a dry pipeline walks the same steps.
class Reproduction {
 public:
  Reproduction(Pipeline& p, const ReproduceArgs& a)
      : p_(p), a_(a), q_(a.quick), R_(p.dir()), W_(std::to_string(a.workers)), T_(R_ + "/tables/"),
        suite_(q_ ? "drawer-close" : "all"), train_suite_(q_ ? "drawer-close,button-press" : "all") {}
  // The recipe: demonstrations, stage I with two rounds of targeted extras, replay GRPO, the
  // validation that picks stage II's start, and stage II (MO-VLA setting B) on it.
  void recipe();
  // The test evaluation of the shipped policy (models/default.json's protocol).
  void test_evaluation();
  // --full's evidence after the recipe, the most telling first.
  void evidence();

 private:
  std::string sz(long quick, long full) const { return std::to_string(q_ ? quick : full); }
  // A training stream's seed in this draw: the shipped lineage's `base` for draw 0. Demonstration
  // seeds move by 10 000 000 per draw, so no draw's demonstrations reach the validation
  // (2000000..) or test (1000000..) seeds, which every draw shares.
  std::string demo_seed(uint64_t base) const { return std::to_string(base + a_.seed * 10000000ull); }
  // A config's seed (initialisation, batches, rollouts) in this draw, into its overrides.
  nlohmann::json seeded(const std::string& base_config, nlohmann::json over) const {
    if (a_.seed == 0) return over;
    const auto j = learn::read_config_file(sieve_path(base_config));
    over["seed"] = j.value("seed", uint64_t{1}) + 1000 * a_.seed;
    return over;
  }
  std::string validate(const std::string& name, const std::string& model);
  std::string validate_words(const std::string& name, const std::string& model);
  std::string targeted(const std::string& round, const std::string& report, const std::string& clean_seed,
                       const std::string& noisy_seed);
  void eval(const std::string& name, const std::string& model, std::vector<std::string> extra, long episodes = 50);
  void demonstrations();
  void stage1();
  void grpo_gate();
  void stage2_shipped();
  void rl_comparisons();
  void stage1_ablations();
  void stage2();
  void mo_vla_settings();
  void grids_and_plots();
  // A stage-II config's overrides at toy size for --quick (two tasks, a few updates).
  nlohmann::json quick_morl(nlohmann::json over) const;

  Pipeline& p_;
  const ReproduceArgs& a_;
  const bool q_;
  // suite_: the evaluation grids' tasks; train_suite_: the demonstrations' and the validations'
  // (--quick: the two tasks its stage II trains on, so that no toy step runs all fourteen).
  const std::string R_, W_, T_, suite_, train_suite_;
  const std::string perturb_ = "none;light:3;background:3;layout:3";
  const std::string words_ = "precisely;carefully;balanced;swiftly;rapidly";
  std::string demos_, bc_, ft_, po_, stage1_, grpo_, grpo_final_, gated_, shipped_;  // gated_: stage II's start
};

// A validation of `model` on the validation seeds (2000000.., held out from training and from
// the test seeds) into runs/<name>/validation.json; returns that path.
std::string Reproduction::validate(const std::string& name, const std::string& model) {
  const std::string json = R_ + "/runs/" + name + "/validation.json";
  p_.step("validate_" + name, {"eval", "--model", model, "--suite", train_suite_, "--episodes", sz(1, 30), "--seed", "2000000",
                               "--keep", "0.5", "--workers", W_, "--json", json});
  return json;
}

// The same over the five preference words, 10 episodes per task and word (140 per word).
std::string Reproduction::validate_words(const std::string& name, const std::string& model) {
  const std::string json = R_ + "/runs/" + name + "/validation_words.json";
  p_.step("validate_words_" + name, {"eval", "--model", model, "--suite", train_suite_, "--episodes", sz(1, 10), "--seed", "2000000",
                                     "--keep", "0.5", "--preference", words_, "--workers", W_, "--json", json});
  return json;
}

// One round of targeted extras: clean and noise-injected (recovery) demonstrations of the tasks
// `report` shows under 90 %; returns the two folders, comma-separated.
std::string Reproduction::targeted(const std::string& round, const std::string& report, const std::string& clean_seed,
                                   const std::string& noisy_seed) {
  const std::string clean = R_ + "/data/" + round, noisy = R_ + "/data/" + round + "_noisy";
  p_.step("demos_" + round, {"demos", "--weak-from", report, "--below", "0.9", "--episodes", sz(2, 100), "--seed",
                             clean_seed, "--workers", W_, "--out", clean});
  p_.step("demos_" + round + "_noisy", {"demos", "--weak-from", report, "--below", "0.9", "--episodes", sz(2, 80),
                                        "--seed", noisy_seed, "--noise", "0.3", "--noise-rho", "0.7", "--workers", W_,
                                        "--out", noisy});
  return clean + "," + noisy;
}

// An evaluation grid (seeds 1000000.., held out from every training seed) into tables/<name>.json.
void Reproduction::eval(const std::string& name, const std::string& model, std::vector<std::string> extra, long episodes) {
  std::vector<std::string> args{"eval", "--model", model, "--suite", suite_, "--episodes", sz(1, episodes), "--workers", W_,
                                "--json", T_ + name + ".json"};
  args.insert(args.end(), extra.begin(), extra.end());
  p_.step("eval_" + name, args);
}

void Reproduction::recipe() {
  // The recipe first, so that its time is measured in one go. Its first steps are
  // models/default.json's commands exactly.
  demonstrations();
  stage1();
  grpo_gate();
  stage2_shipped();
}

// 1. Demonstrations, preference-labelled styles, training randomisation.
void Reproduction::demonstrations() {
  p_.step("demos", {"demos", "--suite", train_suite_, "--episodes", sz(2, 40), "--seed", demo_seed(100000), "--styles", "--randomize",
                    "--workers", W_, "--out", R_ + "/data/demos"});
  p_.step("demos2", {"demos", "--suite", train_suite_, "--episodes", sz(2, 60), "--seed", demo_seed(200000), "--styles", "--randomize",
                     "--workers", W_, "--out", R_ + "/data/demos2"});
  demos_ = R_ + "/data/demos," + R_ + "/data/demos2";
}

// 2. Stage I: BC across keep ratios, then two rounds of targeted extras, each chosen on the
// validation seeds: the tasks the policy solves in under 90 % of 30 episodes get 100 clean and
// 80 noise-injected (recovery) demonstrations, and the policy is trained further on everything
// recorded so far: a 10 000-step fine-tune, then a 3000-step polish at a third of its learning rate.
void Reproduction::stage1() {
  nlohmann::json bc_over = {{"demos", demos_}, {"eval_episodes", 0}, {"workers", a_.workers}};
  if (q_) bc_over["steps"] = 60;
  bc_ = p_.config("bc", "configs/bc_default.json", seeded("configs/bc_default.json", bc_over));
  p_.step("bc", {"train", "bc", "--config", bc_, "--out", R_ + "/runs/bc", "--quiet"});
  const std::string ft_demos =
      demos_ + "," + targeted("weak1", validate("bc", R_ + "/runs/bc/final.ckpt"), demo_seed(300000), demo_seed(260000));
  nlohmann::json ft_over = {{"demos", ft_demos},
                            {"init", R_ + "/runs/bc/final.ckpt"}, {"eval_episodes", 0}, {"workers", a_.workers}};
  if (q_) ft_over["steps"] = 30;
  ft_ = p_.config("bc_finetune", "configs/bc_finetune.json", seeded("configs/bc_finetune.json", ft_over));
  p_.step("bc_finetune", {"train", "bc", "--config", ft_, "--out", R_ + "/runs/bc_finetune", "--quiet"});
  const std::string po_demos =
      ft_demos + "," + targeted("weak2", validate("bc_finetune", R_ + "/runs/bc_finetune/final.ckpt"), demo_seed(310000), demo_seed(270000));
  nlohmann::json po_over = {{"demos", po_demos},
                            {"init", R_ + "/runs/bc_finetune/final.ckpt"}, {"eval_episodes", 0}, {"workers", a_.workers}};
  if (q_) po_over["steps"] = 20;
  po_ = p_.config("bc_polish", "configs/bc_polish.json", seeded("configs/bc_polish.json", po_over));
  p_.step("bc_polish", {"train", "bc", "--config", po_, "--out", R_ + "/runs/bc_polish", "--quiet"});
  stage1_ = R_ + "/runs/bc_polish/final.ckpt";
}

// 3. Pruning-aware GRPO with replay. GRPO's policy goes on to stage II only if it does at least
// as well as its start on the validation seeds: on this benchmark 60 iterations gain or lose a
// few points depending on the start. The choice goes to tables/shipped_choice.md.
void Reproduction::grpo_gate() {
  nlohmann::json go = {{"init", stage1_}, {"workers", a_.workers}};
  if (q_) go.update({{"iterations", 2}, {"groups_per_iter", 2}, {"group_size", 2}, {"minibatch", 16}});
  grpo_ = p_.config("grpo", "configs/grpo_default.json", seeded("configs/grpo_default.json", go));
  p_.step("grpo_replay", {"train", "grpo", "--config", grpo_, "--update", "replay", "--out", R_ + "/runs/grpo_replay", "--quiet"});
  grpo_final_ = R_ + "/runs/grpo_replay/final.ckpt";
  const std::string rl_json = validate("grpo_replay", grpo_final_);
  const std::string bc_json = validate("bc_polish", stage1_);
  // A dry walk before the gate has run names the steps as if GRPO were shipped.
  const bool gated = std::filesystem::exists(rl_json) && std::filesystem::exists(bc_json);
  const long rl = gated || !p_.dry() ? eval::report_successes(rl_json) : 0;
  const long bc_only = gated || !p_.dry() ? eval::report_successes(bc_json) : 0;
  gated_ = rl >= bc_only ? grpo_final_ : stage1_;
  if (!p_.dry())
    write_file_atomic(R_ + "/tables/shipped_choice.md",
                      "Validation seeds (" + sz(1, 30) + " episodes per task from seed 2000000, keep 0.5): GRPO " +
                          std::to_string(rl) + ", its start (the polished BC policy) " + std::to_string(bc_only) +
                          " successes. Stage II starts from: `" + gated_ + "`.\n");
}

// 4. Stage II (MO-VLA setting B): the episodic search for the preference-only gain on the frozen
// head of the gate's choice, each pair scored at nine preferences within 0.2 of its own
// (configs/morl_es_near_on_shipped.json). It raised mean HV and EU over its start on every
// training seed measured, and kept success within a point on every word on three seeds of four
// (docs/learning.md), so a second gate ships it only if, over the five words on the validation
// seeds, its mean expected utility is higher than its start's and its successes are no fewer.
// The choice goes to tables/stage2_choice.md.
void Reproduction::stage2_shipped() {
  auto mb = p_.config("morl_b", "configs/morl_es_near_on_shipped.json",
                      seeded("configs/morl_es_near_on_shipped.json", quick_morl({{"init", gated_}, {"workers", a_.workers}})));
  p_.step("morl_b", {"train", "morl", "--config", mb, "--out", R_ + "/runs/morl_b", "--quiet"});
  const std::string morl = R_ + "/runs/morl_b/final.ckpt";
  const std::string mo_json = validate_words("morl_b", morl);
  const std::string start_json = validate_words("stage2_start", gated_);
  const bool validated = std::filesystem::exists(mo_json) && std::filesystem::exists(start_json);
  if (!validated && p_.dry()) {  // a dry walk before the gate has run names the steps as if stage II were shipped
    shipped_ = morl;
    return;
  }
  const nlohmann::json mo = nlohmann::json::parse(read_file(mo_json)), start = nlohmann::json::parse(read_file(start_json));
  const long ok_mo = eval::report_successes(mo), ok_start = eval::report_successes(start);
  const double eu_mo = learn::mean_of_fronts(mo, "expected_utility"), eu_start = learn::mean_of_fronts(start, "expected_utility");
  shipped_ = eu_mo > eu_start && ok_mo >= ok_start ? morl : gated_;
  char buf[256];
  std::snprintf(buf, sizeof buf, "stage II %ld successes, mean EU %.3f; its start %ld, %.3f", ok_mo, eu_mo, ok_start, eu_start);
  if (!p_.dry())
    write_file_atomic(R_ + "/tables/stage2_choice.md",
                      "Validation seeds (" + sz(1, 10) + " episodes per task and preference word from seed 2000000, keep 0.5): " +
                          buf + ". Shipped: `" + shipped_ + "`.\n");
}

// The test protocol of models/default.json: every task, keep 0.5, the balanced preference.
void Reproduction::test_evaluation() { eval("shipped", shipped_, {"--keep", "0.5"}); }

void Reproduction::evidence() {
  rl_comparisons();
  stage1_ablations();
  stage2();
  mo_vla_settings();
  grids_and_plots();
}

// Table 1: GRPO from the same stage-I policy with every token (RLinf's full-token RL,
// PARL-VLA's baseline) against the shipped pruning-aware GRPO under perturbations; the five
// preference words (MO-VLA Fig. 2); full-token and mismatched-budget updates (Fig. 3); GRPO at
// fixed budgets 0.3 / 0.4 against the spectrum curriculum (Table 3).
void Reproduction::rl_comparisons() {
  p_.step("grpo_fixed_1.0", {"train", "grpo", "--config", grpo_, "--fixed-keep", "1.0", "--out", R_ + "/runs/grpo_fixed_1.0",
                             "--quiet"});
  eval("robust_pruned", grpo_final_, {"--keep", "0.5", "--perturb", perturb_});
  eval("robust_rl_full_tokens", R_ + "/runs/grpo_fixed_1.0/final.ckpt", {"--keep", "1.0", "--perturb", perturb_});
  eval("robust_rl_full_tokens_fastv", R_ + "/runs/grpo_fixed_1.0/final.ckpt",
       {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb_});
  eval("preference_shipped", shipped_, {"--keep", "0.5", "--preference", words_});
  for (std::string mode : {"full_tokens", "mismatch"})
    p_.step("grpo_" + mode, {"train", "grpo", "--config", grpo_, "--update", mode, "--out", R_ + "/runs/grpo_" + mode, "--quiet"});
  eval("update_full_tokens", R_ + "/runs/grpo_full_tokens/final.ckpt", {"--keep", "0.5"});
  eval("update_mismatch", R_ + "/runs/grpo_mismatch/final.ckpt", {"--keep", "0.5"});
  p_.step("plot_kl", {"plot", "--metric", "approx_kl", "--title", "approximate KL per iteration", "--out",
                      R_ + "/plots/grpo_kl.png", R_ + "/runs/grpo_replay", R_ + "/runs/grpo_full_tokens",
                      R_ + "/runs/grpo_mismatch"});
  p_.step("plot_grpo_success", {"plot", "--metric", "rollout_success", "--smooth", "5", "--title",
                                "GRPO rollout success (mean of the last 5 iterations)", "--out",
                                R_ + "/plots/grpo_success.png", R_ + "/runs/grpo_replay", R_ + "/runs/grpo_full_tokens",
                                R_ + "/runs/grpo_mismatch"});
  for (std::string k : {"0.3", "0.4"})
    p_.step("grpo_fixed_" + k, {"train", "grpo", "--config", grpo_, "--fixed-keep", k, "--out", R_ + "/runs/grpo_fixed_" + k, "--quiet"});
  eval("spectrum_replay", grpo_final_, {"--keep", "0.3,0.4,0.5"});
  eval("fixed_0.3", R_ + "/runs/grpo_fixed_0.3/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  eval("fixed_0.4", R_ + "/runs/grpo_fixed_0.4/final.ckpt", {"--keep", "0.3,0.4,0.5"});
}

// Stage I ablations: expert relabelling rounds, which made the policy worse on this benchmark
// (docs/learning.md); then the same two-step recipe at one fixed keep ratio: Table 3's fixed
// budgets (against the spectrum's same two steps), and at 1.0, polished on stage I's data like
// stage I, the full-token-trained policy of Table 1, whose comparison for the stage-I recipe
// follows at once: pruning-aware (spectrum) training at keep 0.5 against the full-token-trained
// policy, with every token and with evaluation-only pruning.
void Reproduction::stage1_ablations() {
  auto dg = p_.config("dagger", "configs/bc_dagger.json",
                      {{"demos", demos_}, {"init", R_ + "/runs/bc/final.ckpt"}, {"eval_episodes", 0},
                       {"workers", a_.workers},
                       {"dagger", {{"rounds", q_ ? 1 : 4}, {"episodes_per_task", q_ ? 1 : 12},
                                   {"steps_per_round", q_ ? 30 : 2500}, {"beta", 0.3}, {"seed", 3000000}}}});
  p_.step("dagger", {"train", "bc", "--config", dg, "--out", R_ + "/runs/dagger", "--quiet"});
  const std::string full = R_ + "/runs/bc_fixed_1.0_polish/final.ckpt";
  for (std::string k : {"1.0", "0.3", "0.4"}) {
    p_.step("bc_fixed_" + k, {"train", "bc", "--config", bc_, "--fixed-keep", k, "--out", R_ + "/runs/bc_fixed_" + k, "--quiet"});
    p_.step("bc_fixed_" + k + "_finetune", {"train", "bc", "--config", ft_, "--init", R_ + "/runs/bc_fixed_" + k + "/final.ckpt",
                                            "--fixed-keep", k, "--out", R_ + "/runs/bc_fixed_" + k + "_finetune", "--quiet"});
    if (k != "1.0") continue;
    p_.step("bc_fixed_1.0_polish", {"train", "bc", "--config", po_, "--init", R_ + "/runs/bc_fixed_1.0_finetune/final.ckpt",
                                    "--fixed-keep", "1.0", "--out", R_ + "/runs/bc_fixed_1.0_polish", "--quiet"});
    eval("robust_full_trained", full, {"--keep", "1.0", "--perturb", perturb_});
    eval("robust_stage1", stage1_, {"--keep", "0.5", "--perturb", perturb_});
    eval("robust_full_trained_fastv", full, {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb_});
  }
}

nlohmann::json Reproduction::quick_morl(nlohmann::json over) const {
  over["eval_episodes"] = 0;  // the grids below evaluate every run (the trainer's own is tested on its own)
  if (q_)
    over.update({{"iterations", 2}, {"episodes_per_iter", 4}, {"updates_per_iter", 20}, {"batch", 32},
                 {"warmup_updates", 20}, {"tasks", {"drawer-close", "button-press"}}});
  return over;
}

// 4. Multi-objective stage II on the stage-I backbone: FiLM, concat, no BC, no warm-up.
// configs/morl_default.json holds the settings docs/learning.md measured (GPI-LS, BC weight
// 10); each run's own end-of-run evaluation is left to the 50-episode grids below.
void Reproduction::stage2() {
  nlohmann::json mo = quick_morl({{"init", stage1_}, {"workers", a_.workers}});
  auto morl = p_.config("morl", "configs/morl_default.json", mo);
  p_.step("morl_film", {"train", "morl", "--config", morl, "--out", R_ + "/runs/morl_film", "--quiet"});
  p_.step("morl_concat", {"train", "morl", "--config", morl, "--head", "concat", "--out", R_ + "/runs/morl_concat", "--quiet"});
  // concat's head starts fresh; a fresh FiLM head is its like-for-like comparison
  p_.step("morl_film_fresh", {"train", "morl", "--config", morl, "--fresh-head", "--out", R_ + "/runs/morl_film_fresh", "--quiet"});
  p_.step("morl_capql", {"train", "morl", "--config", morl, "--variant", "capql", "--out", R_ + "/runs/morl_capql", "--quiet"});
  p_.step("morl_no_bc", {"train", "morl", "--config", morl, "--no-bc", "--out", R_ + "/runs/morl_no_bc", "--quiet"});
  p_.step("morl_no_warmup", {"train", "morl", "--config", morl, "--no-warmup", "--out", R_ + "/runs/morl_no_warmup", "--quiet"});
  for (std::string w : {"efficiency", "safety"})  // the single-objective baselines
    p_.step("morl_" + w, {"train", "morl", "--config", morl, "--weights", w, "--out", R_ + "/runs/morl_" + w, "--quiet"});
}

// 4b. MO-VLA's two settings, as docs/learning.md measures them. A, the paper's: stage I is BC
// on demonstrations of one style (the balanced expert) with the preference input drawn at
// random, so it cannot know what a word asks; stage II (the preference-only gain on its frozen
// head, reading the raw preference beside the frozen embedding, trained by the episodic gain
// search with 56 episodes per iteration, each pair scored at nine preferences within 0.3 of
// its own, a success weight of 5, 160 iterations, a speed offset and a scale of the
// preference's share per task, the strata dealt afresh each iteration, each fifth of the
// preferences scaled by its own spread and each iteration's pairs dealt over the tasks by their
// spread: configs/morl_es_blind_bins_spread_long.json, measured in docs/learning.md) from it, with
// the single-objective baselines trained the same way. B is the recipe's own stage II
// (runs/morl_b), compared below with its start.
void Reproduction::mo_vla_settings() {
  const std::string balanced = R_ + "/data/balanced";
  p_.step("demos_balanced", {"demos", "--suite", train_suite_, "--episodes", sz(2, 100), "--seed", demo_seed(500000), "--speed",
                             "0.675", "--smoothness", "0.3", "--randomize", "--workers", W_, "--out", balanced});
  nlohmann::json bo = {{"demos", balanced}, {"eval_episodes", 0}, {"workers", a_.workers}};
  if (q_) bo["steps"] = 60;
  auto blind = p_.config("bc_blind", "configs/bc_blind.json", seeded("configs/bc_blind.json", bo));
  p_.step("bc_blind", {"train", "bc", "--config", blind, "--out", R_ + "/runs/bc_blind", "--quiet"});
  auto ma = p_.config("morl_a", "configs/morl_es_blind_bins_spread_long.json",
                      seeded("configs/morl_es_blind_bins_spread_long.json",
                             quick_morl({{"init", R_ + "/runs/bc_blind/final.ckpt"}, {"workers", a_.workers}})));
  p_.step("morl_a", {"train", "morl", "--config", ma, "--out", R_ + "/runs/morl_a", "--quiet"});
  for (std::string w : {"efficiency", "safety"})
    p_.step("morl_a_" + w, {"train", "morl", "--config", ma, "--weights", w, "--out", R_ + "/runs/morl_a_" + w, "--quiet"});
}

// 5. The remaining evaluation grids and the single-objective baselines' joined front;
// 6. the stage-II training curves.
void Reproduction::grids_and_plots() {
  const std::string& R = R_;
  eval("stage1", stage1_, {"--keep", "0.5"});
  if (gated_ != stage1_) eval("gated", gated_, {"--keep", "0.5"});  // GRPO's, when stage II started from it
  eval("stage1_before_finetune", R + "/runs/bc/final.ckpt", {"--keep", "0.5"});
  eval("stage1_before_polish", R + "/runs/bc_finetune/final.ckpt", {"--keep", "0.5"});
  eval("stage1_dagger", R + "/runs/dagger/final.ckpt", {"--keep", "0.5"});
  for (std::string k : {"0.3", "0.4", "1.0"})
    eval("bc_fixed_" + k, R + "/runs/bc_fixed_" + k + "_finetune/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  // their like-for-like spectrum counterpart: the same two steps with keep ratios U(0.25, 1)
  eval("spectrum_bc_finetune", R + "/runs/bc_finetune/final.ckpt", {"--keep", "0.3,0.4,0.5"});
  eval("robust_full_tokens", grpo_final_, {"--keep", "1.0", "--perturb", perturb_});
  eval("robust_fastv", grpo_final_, {"--keep", "0.5", "--ranking", "fastv", "--perturb", perturb_});
  for (std::string m : {"film", "concat", "film_fresh", "capql", "no_bc", "no_warmup"})
    eval("preference_" + m, R + "/runs/morl_" + m + "/final.ckpt", {"--keep", "0.5", "--preference", words_});
  // the one of GRPO's policy and its start that stage II did not start from (that one runs below)
  if (gated_ == stage1_)
    eval("preference_grpo", grpo_final_, {"--keep", "0.5", "--preference", words_});
  else
    eval("preference_stage1", stage1_, {"--keep", "0.5", "--preference", words_});
  eval("single_efficiency", R + "/runs/morl_efficiency/final.ckpt", {"--keep", "0.5", "--preference", "1,0"});
  eval("single_safety", R + "/runs/morl_safety/final.ckpt", {"--keep", "0.5", "--preference", "0,1"});
  p_.step("front_single_objective", {"front", T_ + "single_efficiency.json", T_ + "single_safety.json", "--json",
                                     T_ + "front_single_objective.json", "--markdown", T_ + "front_single_objective.md"});
  // MO-VLA's settings, A and B at the shipped policy's 50 episodes per task and word (700 per
  // word: at 140 a word's mean efficiency return moves by 0.07 per success, as much as the
  // words differ), B's start beside preference_shipped above; the returns per word of all four.
  const std::vector<std::string> wk = {"--keep", "0.5", "--preference", words_};
  eval("preference_a_stage1", R + "/runs/bc_blind/final.ckpt", wk);
  eval("preference_a_morl", R + "/runs/morl_a/final.ckpt", wk);
  eval("single_a_efficiency", R + "/runs/morl_a_efficiency/final.ckpt", {"--keep", "0.5", "--preference", "1,0"});
  eval("single_a_safety", R + "/runs/morl_a_safety/final.ckpt", {"--keep", "0.5", "--preference", "0,1"});
  p_.step("front_a_single_objective", {"front", T_ + "single_a_efficiency.json", T_ + "single_a_safety.json", "--json",
                                       T_ + "front_a_single_objective.json", "--markdown", T_ + "front_a_single_objective.md"});
  eval("preference_b_start", gated_, wk);
  p_.step("plot_mo_vla_returns", {"front", T_ + "preference_a_stage1.json", T_ + "preference_a_morl.json",
                                  T_ + "preference_b_start.json", T_ + "preference_shipped.json", "--returns-png",
                                  R + "/plots/mo_vla_returns.png"});
  p_.step("plot_morl", {"plot", "--metric", "rollout_success", "--title", "stage II rollout success", "--out",
                        R + "/plots/morl_success.png", R + "/runs/morl_film", R + "/runs/morl_concat", R + "/runs/morl_capql",
                        R + "/runs/morl_no_bc", R + "/runs/morl_no_warmup"});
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
  Pipeline p(a.out, a.quick, a.report, a.launch);
  if (!a.report)
    std::printf("sieve reproduce %s into %s (draw %llu)\n", a.quick ? "--quick" : a.recipe ? "--recipe" : "--full",
                p.dir().c_str(), static_cast<unsigned long long>(a.seed));
  Reproduction r(p, a);
  r.recipe();
  p.end_recipe();
  r.test_evaluation();
  const std::string draw = a.seed ? " --seed " + std::to_string(a.seed) : std::string();
  if (a.recipe) return write_report(p, "--recipe" + draw);  // (a dry walk goes on: it lists --full's steps)
  r.evidence();
  return write_report(p, a.report ? "--report: the steps finished so far" : "--full" + draw);
}

CommandRegistrar reproduce_reg("reproduce", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<ReproduceArgs>();
  auto* s = root.add_subcommand("reproduce", "regenerate every learning table and plot into a report folder (resumable)");
  s->add_flag("--quick", a->quick, "every step at toy size: a smoke test of the pipeline (minutes)");
  s->add_flag("--recipe", a->recipe, "only the training recipe (extras chosen on validation seeds) and its test evaluation (about an hour)");
  s->add_flag("--full", a->full, "the recipe, every ablation and every table (hours; rerun to resume)");
  s->add_flag("--report", a->report, "rewrite report.md from the steps a folder has finished and list those still to run, running nothing");
  s->add_option("--out", a->out, "report folder")->capture_default_str();
  s->add_option("--workers", a->workers, "workers (processes) for demonstrations, rollouts and evaluation")->capture_default_str();
  s->add_option("--seed", a->seed,
                "the draw: every training stream's seed (demonstrations, initialisation, batches, rollouts) moves "
                "with it; validation and test seeds do not; 0 is the shipped policy's lineage")
      ->capture_default_str()
      ->check(kNonNegativeInteger);
  s->add_option("--launch", a->launch,
                "run every step that deals its work to ranks (demos, eval, train bc|grpo|morl) under this launcher, "
                "e.g. 'mpirun -np 4 --hostfile hosts'; the results are the same bytes, and a run resumes with "
                "another launcher or none (the folder must be at the same path on every host)");
  return [a] { return run_reproduce(*a); };
});

}  // namespace
}  // namespace sieve::app
