// `sieve plot --metric approx_kl --out F.png RUN_DIR...`: one metric of several training
// runs (their metrics.jsonl) as lines — e.g. the approximate KL of the replay ablation.
// `--smooth N` plots the trailing mean of the last N values (per-iteration rollout success
// over 32 rollouts is too noisy to compare runs by eye).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "app/cli.h"
#include "common/files.h"
#include "image/plot.h"

namespace sieve::app {
namespace {

struct PlotArgs {
  std::string metric = "approx_kl", out, title;
  std::vector<std::string> runs;
  int smooth = 1;
};

// Trailing mean over the last n values (fewer at the start).
std::vector<double> trailing_mean(const std::vector<double>& y, int n) {
  std::vector<double> out(y.size());
  double sum = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    sum += y[i];
    if (i >= static_cast<size_t>(n)) sum -= y[i - n];
    out[i] = sum / static_cast<double>(std::min(i + 1, static_cast<size_t>(n)));
  }
  return out;
}

int run_plot(const PlotArgs& a) {
  if (a.smooth < 1) throw UsageError("--smooth must be >= 1 (1 plots the values as logged)");
  std::vector<image::Series> series;
  for (const auto& dir : a.runs) {
    std::string path = dir + "/metrics.jsonl";
    std::string text;
    try {
      text = read_file(path);
    } catch (const std::runtime_error& e) {
      throw UsageError(e.what());
    }
    image::Series s;
    s.name = std::filesystem::path(dir).filename().string();
    std::istringstream in(text);
    std::string line;
    while (std::getline(in, line)) {
      auto j = nlohmann::json::parse(line, nullptr, false);
      if (j.is_discarded() || !j.contains(a.metric) || !j.contains("step")) continue;
      s.x.push_back(j["step"].get<double>());
      s.y.push_back(j[a.metric].get<double>());
    }
    if (s.x.empty()) throw UsageError("'" + path + "' has no '" + a.metric + "' values");
    if (a.smooth > 1) s.y = trailing_mean(s.y, a.smooth);
    for (size_t i = 0; i < s.x.size(); ++i)
      std::printf("%s step %.0f %s %.6g\n", s.name.c_str(), s.x[i], a.metric.c_str(), s.y[i]);
    series.push_back(std::move(s));
  }
  std::string ylabel = a.smooth > 1 ? a.metric + " (mean of last " + std::to_string(a.smooth) + ")" : a.metric;
  image::write_lines_png(series, a.title.empty() ? a.metric : a.title, ylabel, a.out);
  std::printf("wrote %s\n", a.out.c_str());
  return 0;
}

CommandRegistrar plot_reg("plot", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<PlotArgs>();
  auto* s = root.add_subcommand("plot", "plot a metric of training runs (metrics.jsonl) to PNG");
  s->add_option("--metric", a->metric, "metric name, e.g. approx_kl, rollout_success, loss")->capture_default_str();
  s->add_option("--title", a->title, "plot title");
  s->add_option("--smooth", a->smooth, "plot the trailing mean of the last N values")->capture_default_str();
  s->add_option("--out", a->out, "output PNG")->required();
  s->add_option("runs", a->runs, "run folders")->required();
  return [a] { return run_plot(*a); };
});

}  // namespace
}  // namespace sieve::app
