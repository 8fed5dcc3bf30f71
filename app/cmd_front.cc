// `sieve front A.json B.json ... [--json OUT] [--markdown OUT]`: the combined Pareto front of several
// evaluation reports, per task, perturbation and keep ratio, with its hypervolume and expected
// utility — e.g. the efficiency-only and safety-only baselines joined into one front, to set
// beside one preference-conditioned policy's front (MO-VLA Fig. 3).
#include <nlohmann/json.hpp>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "app/cli.h"
#include "common/files.h"
#include "eval/eval.h"
#include "image/plot.h"

namespace sieve::app {
namespace {

struct FrontArgs {
  std::vector<std::string> reports;
  std::string json_out, md_out, returns_png;
};

// MO-VLA's returns per preference: for each report, the mean efficiency and safety return over its
// cells at each preference, against the preference's efficiency weight (0.1 "precisely" .. 0.9
// "rapidly"), efficiency above and safety below. Where every cell of a report gives its returns'
// spread (returns_sd), each mean carries a bar of one standard error, sqrt(sum sd^2 / n) / cells.
void write_returns_png(const std::vector<std::pair<std::string, nlohmann::json>>& reports, const std::string& path) {
  // one panel per objective, as their scales differ; a report has the same colour in both
  std::vector<image::Panel> panels = {
      {"mean efficiency return per preference (0.1 precisely .. 0.9 rapidly)", "efficiency", "efficiency weight", {}, true},
      {"mean safety return per preference", "safety", "efficiency weight", {}, true}};
  for (const auto& [name, rep] : reports) {
    struct Acc {
      std::array<double, 2> sum{}, var_of_mean{};  // per objective: sum of cell means, sum of sd^2 / n
      double cells = 0;
    };
    const std::array<const char*, 2> objectives = {"efficiency", "safety"};
    std::map<double, Acc> by_w;  // by w_eff
    bool spread = true;
    for (const auto& c : rep.value("cells", nlohmann::json::array())) {
      if (!c.contains("returns") || !c.contains("preference") || c.value("episodes", 0) == 0) continue;
      Acc& acc = by_w[c["preference"]["weights"][0].get<double>()];
      acc.cells += 1;
      spread = spread && c.contains("returns_sd");
      for (int k = 0; k < 2; ++k) {
        acc.sum[k] += c["returns"][objectives[k]].get<double>();
        if (spread) acc.var_of_mean[k] += std::pow(c["returns_sd"][objectives[k]].get<double>(), 2) / c["episodes"].get<double>();
      }
    }
    std::array<image::Series, 2> s = {image::Series{name, {}, {}, {}}, image::Series{name, {}, {}, {}}};
    for (const auto& [w, acc] : by_w)
      for (int k = 0; k < 2; ++k) {
        s[k].x.push_back(w);
        s[k].y.push_back(acc.sum[k] / acc.cells);
        if (spread) s[k].err.push_back(std::sqrt(acc.var_of_mean[k]) / acc.cells);
      }
    panels[0].series.push_back(s[0]);
    panels[1].series.push_back(s[1]);
  }
  image::write_panels_png(panels, path);
}

// runs/X/eval.json is named X; anything else by its file name without the extension.
std::string report_name(const std::string& path) {
  std::filesystem::path p(path);
  if (p.filename() == "eval.json" && p.has_parent_path() && !p.parent_path().filename().empty())
    return p.parent_path().filename().string();
  return p.stem().string();
}

int run_front(const FrontArgs& a) {
  std::vector<std::pair<std::string, nlohmann::json>> reports;
  for (const auto& path : a.reports) reports.emplace_back(report_name(path), load_json_file(path, "evaluation report"));
  eval::EvalReport joined;
  try {
    joined.fronts = eval::join_fronts(reports);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (joined.fronts.empty()) throw UsageError("the reports hold no finished cells");

  std::string md = "| task | perturbation | keep | points | hypervolume | expected utility |\n|---|---|---|---|---|---|\n";
  char buf[512];
  double hv = 0, eu = 0;
  for (const auto& f : joined.fronts) {
    std::snprintf(buf, sizeof buf, "| %s | %s | %.2f | %zu | %.1f | %.3f |\n", f.task.c_str(), f.perturbation.c_str(),
                  f.keep_ratio, f.points.size(), f.hypervolume, f.expected_utility);
    md += buf;
    hv += f.hypervolume / joined.fronts.size();
    eu += f.expected_utility / joined.fronts.size();
  }
  std::snprintf(buf, sizeof buf,
                "| **mean** | | | | **%.1f** | **%.3f** |\n\nreference point (%.0f, %.0f); expected utility over 50 "
                "equally spaced weights\n",
                hv, eu, eval::kHvReference[0], eval::kHvReference[1]);
  md += buf;
  std::fputs(md.c_str(), stdout);
  if (!a.md_out.empty()) {
    std::string names;
    for (const auto& [name, rep] : reports) names += (names.empty() ? "" : ", ") + name;
    write_file_atomic(a.md_out, "Joined front of " + names + ".\n\n" + md);
  }
  if (!a.returns_png.empty()) {
    write_returns_png(reports, a.returns_png);
    std::printf("wrote %s\n", a.returns_png.c_str());
  }
  if (!a.json_out.empty()) {
    auto j = joined.to_json();
    j.erase("cells");
    nlohmann::json names = nlohmann::json::array();
    for (const auto& [name, rep] : reports) names.push_back(name);
    j["reports"] = names;
    j["mean_hypervolume"] = hv;
    j["mean_expected_utility"] = eu;
    write_file_atomic(a.json_out, j.dump(1) + "\n");
    std::printf("wrote %s\n", a.json_out.c_str());
  }
  return 0;
}

CommandRegistrar front_reg("front", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<FrontArgs>();
  auto* s = root.add_subcommand("front", "join the cells of several evaluation reports into one Pareto front per task");
  s->add_option("reports", a->reports, "evaluation JSON files (sieve eval --json, or a run's eval.json)")->required();
  s->add_option("--json", a->json_out, "write the joined fronts here");
  s->add_option("--returns-png", a->returns_png,
                "also plot each report's mean efficiency and safety return per preference (MO-VLA's figure)");
  s->add_option("--markdown", a->md_out, "write the table here");
  return [a] { return run_front(*a); };
});

}  // namespace
}  // namespace sieve::app
