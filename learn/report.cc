// The report of a `sieve reproduce` folder: the papers' comparisons from its tables. See report.h.
#include "learn/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "common/files.h"

namespace sieve::learn {
namespace {

using nlohmann::json;

struct Tally {
  long s = 0, n = 0;
  void add(const json& cell) {
    s += cell.at("successes").get<long>();
    n += cell.at("episodes").get<long>();
  }
  double rate() const { return n > 0 ? 100.0 * double(s) / double(n) : 0.0; }
};

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}
std::string pct(const Tally& t) { return t.n > 0 ? fmt("%.1f", t.rate()) : "–"; }
std::string pct_count(const Tally& t) {
  return t.n > 0 ? pct(t) + " (" + std::to_string(t.s) + "/" + std::to_string(t.n) + ")" : "–";
}
std::string signed_points(double v) { return fmt("%+.1f", v); }
// "### title\n\n| a | b |\n|---|---|\n": a table's heading (none when title is ""), column names
// and separator row.
std::string table_head(const std::string& title, const std::vector<std::string>& columns) {
  std::string md = (title.empty() ? "" : "### " + title + "\n\n") + "|", rule = "|";
  for (const auto& c : columns) {
    md += " " + c + " |";
    rule += "---|";
  }
  return md + "\n" + rule + "\n";
}
// a's columns, then b's
std::vector<std::string> concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}
std::string keep_label(double k) { return fmt("%.2f", k); }

// An evaluation report, or nullopt when the file does not exist.
std::optional<json> load_report(const std::string& path) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    json j = json::parse(read_file(path));
    if (!j.is_object() || (!j.contains("cells") && !j.contains("fronts")))
      throw std::runtime_error("no cells and no fronts");
    for (const auto& c : j.value("cells", json::array()))
      if (!c.is_object() || !c.contains("task") || !c.value("successes", json()).is_number_integer() ||
          !c.value("episodes", json()).is_number_integer() || !c.value("keep_ratio", json()).is_number())
        throw std::runtime_error("a cell without task, successes, episodes and keep_ratio");
    return j;
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read the evaluation report '" + path + "': " + e.what());
  }
}

struct Row {
  std::string name, label;
};

// The rows of `rows` whose report exists under dir/tables, with their reports.
std::vector<std::pair<Row, json>> present(const std::string& dir, const std::vector<Row>& rows) {
  std::vector<std::pair<Row, json>> out;
  for (const auto& r : rows)
    if (auto j = load_report(dir + "/tables/" + r.name + ".json")) out.emplace_back(r, std::move(*j));
  return out;
}

// Successes pooled per key, in order of first appearance.
using Pooled = std::vector<std::pair<std::string, Tally>>;

// Pooled successes of the cells for which key(cell) gives the same string.
template <class Key>
Pooled pool(const json& report, Key key) {
  Pooled out;
  for (const auto& c : report.value("cells", json::array())) {
    std::string k = key(c);
    auto it = std::find_if(out.begin(), out.end(), [&](auto& p) { return p.first == k; });
    if (it == out.end()) it = out.insert(out.end(), {k, Tally{}});
    it->second.add(c);
  }
  return out;
}
Tally pooled(const Pooled& v, const std::string& k) {
  for (const auto& [key, t] : v)
    if (key == k) return t;
  return {};
}
Tally pooled_all(const json& report) {
  Tally t;
  for (const auto& c : report.value("cells", json::array())) t.add(c);
  return t;
}
// Union of the keys over several pooled rows, in order of first appearance.
std::vector<std::string> union_keys(const std::vector<Pooled>& rows) {
  std::vector<std::string> keys;
  for (const auto& r : rows)
    for (const auto& [k, t] : r)
      if (std::find(keys.begin(), keys.end(), k) == keys.end()) keys.push_back(k);
  return keys;
}

// "0.50" or "0.50 (fastv ranking)": the keep ratios and ranking an evaluation used.
std::string budget_of(const json& report) {
  std::vector<std::string> keeps;
  for (const auto& c : report.value("cells", json::array())) {
    std::string k = keep_label(c.at("keep_ratio").get<double>());
    if (std::find(keeps.begin(), keeps.end(), k) == keeps.end()) keeps.push_back(k);
  }
  std::string s;
  for (const auto& k : keeps) s += (s.empty() ? "" : ", ") + k;
  if (report.contains("grid") && report["grid"].value("ranking", "learned") != "learned")
    s += " (" + report["grid"]["ranking"].get<std::string>() + " ranking)";
  return s;
}

std::string stage_one_table(const std::string& dir) {
  auto rows = present(dir, {{"stage1_before_finetune", "BC on the demonstrations"},
                            {"stage1_before_polish", "+ fine-tune on the first round of extras"},
                            {"stage1", "+ polish on the second round (stage I)"},
                            {"stage1_dagger", "BC + expert relabelling (DAgger rounds)"},
                            {"gated", "pruning-aware GRPO (the validation gate's choice)"},
                            {"shipped", "shipped (the stage-II gate's choice)"}});
  if (rows.size() < 2) return "";
  std::vector<Pooled> by_suite;
  for (auto& [r, j] : rows) by_suite.push_back(pool(j, [](const json& c) { return c.value("suite", "?"); }));
  auto suites = union_keys(by_suite);
  std::string md = table_head("Stage I, step by step: test success (%) at the evaluated keep ratio",
                              concat(concat({"policy", "keep"}, suites), {"all"}));
  for (size_t i = 0; i < rows.size(); ++i) {
    md += "| " + rows[i].first.label + " | " + budget_of(rows[i].second) + " |";
    for (const auto& s : suites) md += " " + pct_count(pooled(by_suite[i], s)) + " |";
    md += " " + pct_count(pooled_all(rows[i].second)) + " |\n";
  }
  return md;
}

std::string robustness_table(const std::string& dir) {
  auto rows = present(dir, {{"robust_pruned", "pruning-aware GRPO (replay)"},
                            {"robust_full_tokens", "the same policy, every token"},
                            {"robust_fastv", "the same policy, FastV-style ranking"},
                            {"robust_rl_full_tokens", "full-token GRPO (fixed ρ = 1.0)"},
                            {"robust_rl_full_tokens_fastv", "full-token GRPO, evaluation-only pruning (FastV-style)"},
                            {"robust_stage1", "pruning-aware BC (stage I)"},
                            {"robust_full_trained", "full-token BC (fixed ρ = 1.0, polished like stage I)"},
                            {"robust_full_trained_fastv", "full-token BC, evaluation-only pruning (FastV-style)"}});
  if (rows.size() < 2) return "";
  auto kind = [](const json& c) { return c.value("perturbation", "none"); };
  std::vector<Pooled> by_kind;
  std::vector<Tally> perturbed(rows.size()), clean(rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    by_kind.push_back(pool(rows[i].second, kind));
    for (const auto& [k, t] : by_kind.back()) {
      Tally& dst = k == "none" ? clean[i] : perturbed[i];
      dst.s += t.s;
      dst.n += t.n;
    }
  }
  auto kinds = union_keys(by_kind);
  std::string md = table_head("Robustness (PARL-VLA Table 1): test success (%) over all tasks, per perturbation",
                              concat(concat({"policy", "keep"}, kinds), {"perturbed, pooled"}));
  for (size_t i = 0; i < rows.size(); ++i) {
    md += "| " + rows[i].first.label + " | " + budget_of(rows[i].second) + " |";
    for (const auto& k : kinds) md += " " + pct(pooled(by_kind[i], k)) + " |";
    md += " " + pct_count(perturbed[i]) + " |\n";
  }
  // The robustness comparisons: pruning-aware training at keep 0.5 against full-token training
  // (the aim: at least 3 points higher under perturbation) and against evaluation-only pruning.
  const std::vector<std::pair<std::string, std::string>> pairs = {{"robust_pruned", "robust_rl_full_tokens"},
                                                                  {"robust_pruned", "robust_rl_full_tokens_fastv"},
                                                                  {"robust_stage1", "robust_full_trained"},
                                                                  {"robust_stage1", "robust_full_trained_fastv"}};
  auto index = [&](const std::string& n) -> int {
    for (size_t i = 0; i < rows.size(); ++i)
      if (rows[i].first.name == n) return static_cast<int>(i);
    return -1;
  };
  std::string diffs;
  for (const auto& [a, b] : pairs) {
    int ia = index(a), ib = index(b);
    if (ia < 0 || ib < 0) continue;
    diffs += "- " + rows[ia].first.label + " against " + rows[ib].first.label + ": " +
             signed_points(perturbed[ia].rate() - perturbed[ib].rate()) + " points under perturbation, " +
             signed_points(clean[ia].rate() - clean[ib].rate()) + " without.\n";
  }
  if (!diffs.empty()) md += "\n" + diffs;
  return md;
}

std::string budget_table(const std::string& dir) {
  auto rows = present(dir, {{"spectrum_replay", "GRPO, keep-ratio curriculum"},
                            {"fixed_0.3", "GRPO, fixed ρ = 0.3"},
                            {"fixed_0.4", "GRPO, fixed ρ = 0.4"},
                            {"spectrum_bc_finetune", "BC + fine-tune, ρ ~ U(0.25, 1)"},
                            {"bc_fixed_0.3", "BC + fine-tune, fixed ρ = 0.3"},
                            {"bc_fixed_0.4", "BC + fine-tune, fixed ρ = 0.4"},
                            {"bc_fixed_1.0", "BC + fine-tune, fixed ρ = 1.0"}});
  if (rows.size() < 2) return "";
  auto keep = [](const json& c) { return keep_label(c.at("keep_ratio").get<double>()); };
  std::vector<Pooled> by_keep;
  for (auto& [r, j] : rows) by_keep.push_back(pool(j, keep));
  auto keeps = union_keys(by_keep);
  std::sort(keeps.begin(), keeps.end());
  std::vector<std::string> columns{"policy"};
  for (const auto& k : keeps) columns.push_back("ρ=" + k);
  std::string md = table_head("Spectrum against fixed budgets (PARL-VLA Table 3): test success (%) over all tasks",
                              concat(columns, {"mean", "worst"}));
  for (size_t i = 0; i < rows.size(); ++i) {
    md += "| " + rows[i].first.label + " |";
    double sum = 0, worst = 1e9;
    int n = 0;
    for (const auto& k : keeps) {
      Tally t = pooled(by_keep[i], k);
      md += " " + pct(t) + " |";
      if (t.n > 0) {
        sum += t.rate();
        worst = std::min(worst, t.rate());
        ++n;
      }
    }
    md += n > 0 ? " " + fmt("%.1f", sum / n) + " | " + fmt("%.1f", worst) + " |\n" : " – | – |\n";
  }
  return md;
}

// Summary of a GRPO run's metrics.jsonl: iterations, KL and clip fraction over the
// iterations that updated (samples > 0), rollout success over the last five iterations.
struct GrpoSummary {
  int iterations = 0, updated = 0;
  double kl_mean = 0, kl_max = 0, clip_mean = 0, success_last5 = 0;
};
std::optional<GrpoSummary> grpo_summary(const std::string& path) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  GrpoSummary s;
  std::vector<double> success;
  std::istringstream in(read_file(path));
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    json j;
    try {
      j = json::parse(line);
    } catch (const std::exception& e) {
      throw std::runtime_error(path + ":" + std::to_string(lineno) + ": " + e.what());
    }
    if (!j.contains("approx_kl")) continue;
    ++s.iterations;
    success.push_back(j.value("rollout_success", 0.0));
    if (j.value("samples", 0L) <= 0) continue;
    ++s.updated;
    s.kl_mean += j["approx_kl"].get<double>();
    s.kl_max = std::max(s.kl_max, j.value("approx_kl_max", j["approx_kl"].get<double>()));
    s.clip_mean += j.value("clip_fraction", 0.0);
  }
  if (s.updated > 0) {
    s.kl_mean /= s.updated;
    s.clip_mean /= s.updated;
  }
  size_t from = success.size() > 5 ? success.size() - 5 : 0;
  for (size_t i = from; i < success.size(); ++i) s.success_last5 += success[i];
  if (success.size() > from) s.success_last5 /= double(success.size() - from);
  return s;
}

std::string update_table(const std::string& dir) {
  struct Upd {
    std::string run, label;
    std::vector<std::string> evals;  // the first that exists gives the test success
  };
  // the replay run's keep-0.5 test cells are in Table 3's and in Table 1's evaluations
  const std::vector<Upd> upds = {{"grpo_replay", "replayed pruning (k, noise seed)", {"spectrum_replay", "robust_pruned"}},
                                 {"grpo_full_tokens", "updates with every token", {"update_full_tokens"}},
                                 {"grpo_mismatch", "updates with another budget", {"update_mismatch"}}};
  std::string body;
  int n = 0;
  for (const auto& u : upds) {
    auto s = grpo_summary(dir + "/runs/" + u.run + "/metrics.jsonl");
    if (!s) continue;
    ++n;
    std::string test = "–";
    for (const auto& e : u.evals)
      if (auto j = load_report(dir + "/tables/" + e + ".json")) {
        // in distribution, keep 0.5
        test = pct_count(pooled(pool(*j,
                                     [](const json& c) {
                                       return c.value("perturbation", "none") + "|" +
                                              keep_label(c.at("keep_ratio").get<double>());
                                     }),
                                "none|" + keep_label(0.5)));
        break;
      }
    body += "| " + u.label + " | " + std::to_string(s->iterations) + " (" + std::to_string(s->updated) + ") | " +
            fmt("%.4f", s->kl_mean) + " | " + fmt("%.4f", s->kl_max) + " | " + fmt("%.3f", s->clip_mean) + " | " +
            fmt("%.1f", 100.0 * s->success_last5) + " | " + test + " |\n";
  }
  if (n < 2) return "";
  return table_head("Replay against full-token and mismatched-budget updates (PARL-VLA Fig. 3)",
                    {"GRPO update", "iterations (with an update)", "mean approx. KL", "max approx. KL",
                     "mean clip fraction", "rollout success, last 5 (%)", "test success at ρ=0.50 (%)"}) +
         body;
}

// Over each (task, perturbation, keep) group of cells, with the preferences ordered by their
// weight on efficiency: how many groups' efficiency returns never fall and safety returns
// never rise. Groups with one preference do not count.
std::pair<int, int> monotone_groups(const json& report, int* groups) {
  std::map<std::string, std::vector<std::pair<double, json>>> by;
  for (const auto& c : report.value("cells", json::array())) {
    std::string key = c.at("task").get<std::string>() + "|" + c.value("perturbation", "none") + "|" +
                      keep_label(c.at("keep_ratio").get<double>());
    by[key].emplace_back(c.at("preference").at("weights").at(0).get<double>(), c);
  }
  int eff = 0, safe = 0;
  *groups = 0;
  for (auto& [k, v] : by) {
    if (v.size() < 2) continue;
    ++*groups;
    std::stable_sort(v.begin(), v.end(), [](auto& a, auto& b) { return a.first < b.first; });
    bool e = true, s = true;
    for (size_t i = 1; i < v.size(); ++i) {
      e = e && v[i].second["returns"]["efficiency"].get<double>() >= v[i - 1].second["returns"]["efficiency"].get<double>();
      s = s && v[i].second["returns"]["safety"].get<double>() <= v[i - 1].second["returns"]["safety"].get<double>();
    }
    eff += e;
    safe += s;
  }
  return {eff, safe};
}

using Rows = std::vector<std::pair<Row, json>>;

// Success, hypervolume, expected utility and monotone returns of every row, side by side.
std::string preference_comparison(const Rows& rows) {
  std::string ref;
  for (const auto& [r, j] : rows)
    if (j.contains("hypervolume_reference") && ref.empty()) {
      const auto& p = j["hypervolume_reference"];
      ref = " Hypervolume reference point (" + fmt("%g", p.at(0).get<double>()) + ", " + fmt("%g", p.at(1).get<double>()) +
            ").";
    }
  std::string md = "### Preference control (MO-VLA Table 1): over the preference words\n\nMeans over the tasks' fronts." + ref +
                   " The last two columns count the (task, perturbation, keep) groups whose efficiency return never "
                   "falls, and safety return never rises, as the weight moves towards efficiency (\"precisely\" → "
                   "\"rapidly\").\n\n" +
                   table_head("", {"policy", "success (%)", "hypervolume", "expected utility", "efficiency rises",
                                   "safety falls"});
  for (const auto& [r, j] : rows) {
    int groups = 0;
    auto [e, s] = monotone_groups(j, &groups);
    Tally t = pooled_all(j);
    md += "| " + r.label + " | " + pct_count(t) + " | " + fmt("%.1f", mean_of_fronts(j, "hypervolume")) + " | " +
          fmt("%.3f", mean_of_fronts(j, "expected_utility")) + " | " +
          (groups ? std::to_string(e) + "/" + std::to_string(groups) : "–") + " | " +
          (groups ? std::to_string(s) + "/" + std::to_string(groups) : "–") + " |\n";
  }
  return md;
}

// One policy's success and mean returns per preference word (MO-VLA Fig. 2's shape), ordered
// by the weight on efficiency. Where every cell gives its returns' standard deviation, each mean
// carries its standard error, sqrt(sum over cells of n sd^2) / N: two words whose means lie
// closer than about twice it are not told apart by this many episodes.
std::string words_table(const std::string& label, const json& report) {
  struct Word {
    std::string label;
    double w = 0, eff = 0, safe = 0, var_eff = 0, var_safe = 0;
    int cells = 0;
    long episodes = 0;
    bool spread = true;  // every cell carried returns_sd
    Tally t;
  };
  std::vector<Word> words;
  for (const auto& c : report.value("cells", json::array())) {
    std::string word = c.at("preference").value("label", "?");
    auto w = std::find_if(words.begin(), words.end(), [&](auto& x) { return x.label == word; });
    if (w == words.end()) {
      w = words.insert(words.end(), Word{});
      w->label = word;
      w->w = c["preference"]["weights"].at(0).get<double>();
    }
    w->eff += c["returns"]["efficiency"].get<double>();
    w->safe += c["returns"]["safety"].get<double>();
    const long n = c.value("episodes", 0L);
    w->episodes += n;
    if (c.contains("returns_sd")) {
      w->var_eff += n * std::pow(c["returns_sd"]["efficiency"].get<double>(), 2);
      w->var_safe += n * std::pow(c["returns_sd"]["safety"].get<double>(), 2);
    } else {
      w->spread = false;
    }
    ++w->cells;
    w->t.add(c);
  }
  std::stable_sort(words.begin(), words.end(), [](auto& a, auto& b) { return a.w < b.w; });
  const bool se = !words.empty() && std::all_of(words.begin(), words.end(), [](auto& w) { return w.spread && w.episodes > 0; });
  std::string md = label + ", per word (means over the tasks' cells" + (se ? ", ± one standard error" : "") + "):\n\n" +
                   table_head("", {"word", "weights (efficiency, safety)", "success (%)", "efficiency return",
                                   "safety return"});
  auto mean = [&](double sum, double var, const Word& w) {
    return fmt("%.2f", sum / w.cells) + (se ? " ± " + fmt("%.2f", std::sqrt(var) / w.episodes) : "");
  };
  for (const auto& w : words)
    md += "| " + w.label + " | (" + fmt("%.2f", w.w) + ", " + fmt("%.2f", 1.0 - w.w) + ") | " + pct_count(w.t) + " | " +
          mean(w.eff, w.var_eff, w) + " | " + mean(w.safe, w.var_safe, w) + " |\n";
  return md;
}

std::string preference_tables(const std::string& dir) {
  auto rows = present(dir, {{"preference_film", "stage II, FiLM head (GPI-LS)"},
                            {"preference_capql", "stage II, FiLM head (CAPQL)"},
                            {"preference_concat", "stage II, concatenation head"},
                            {"preference_film_fresh", "stage II, FiLM head from scratch"},
                            {"preference_no_bc", "stage II, FiLM, no BC regularisation"},
                            {"preference_no_warmup", "stage II, FiLM, no critic warm-up"},
                            {"preference_stage1", "stage I (polished BC), not shipped"},
                            {"preference_grpo", "pruning-aware GRPO, not shipped"},
                            {"preference_b_start", "setting B: stage II's start (the validation gate's choice)"},
                            {"preference_shipped", "shipped (the stage-II gate's choice)"},
                            {"front_single_objective", "single-objective baselines, fronts joined"},
                            {"preference_a_stage1", "setting A: stage I, preference-blind BC on one style"},
                            {"preference_a_morl", "setting A: stage II from it (preference-only gain, episodic search)"},
                            {"front_a_single_objective", "setting A: single-objective baselines, fronts joined"}});
  std::string md = rows.size() >= 2 ? preference_comparison(rows) : "";
  // appends row `name`'s words table (under a heading when there is no comparison); false if absent
  auto words = [&](const char* name) {
    auto it = std::find_if(rows.begin(), rows.end(), [&](auto& p) { return p.first.name == name; });
    if (it == rows.end()) return false;
    md += (md.empty() ? std::string("### Steering by words (MO-VLA Fig. 2)\n") : std::string()) + "\n" +
          words_table(it->first.label, it->second);
    return true;
  };
  // the words table for the first of these that exists, with or without the comparison
  if (!words("preference_shipped")) words("preference_film");
  // and MO-VLA's settings, each policy's words: does stage II make the policy steer (A), and
  // what does it change on top of the shipped one (B)
  for (const char* name : {"preference_a_stage1", "preference_a_morl", "preference_b_start"}) words(name);
  return md;
}

}  // namespace

double mean_of_fronts(const json& report, const char* key) {
  const auto& fronts = report.value("fronts", json::array());
  if (fronts.empty()) return 0;
  double s = 0;
  for (const auto& f : fronts) s += f.at(key).get<double>();
  return s / double(fronts.size());
}

std::string comparison_markdown(const std::string& dir) {
  std::string md;
  for (const std::string& t :
       {stage_one_table(dir), robustness_table(dir), budget_table(dir), update_table(dir), preference_tables(dir)})
    if (!t.empty()) md += (md.empty() ? "" : "\n") + t;
  return md;
}

}  // namespace sieve::learn
