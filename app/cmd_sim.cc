// `sieve demos` records expert demonstrations; `sieve render` writes camera views and
// contact sheets of the benchmark.
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <map>

#include "app/cli.h"
#include "common/binio.h"
#include "common/files.h"
#include "common/numbers.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "image/png.h"
#include "sim/runner.h"

namespace sieve::app {
namespace {

using sim::Perturbation;

std::vector<std::string> tasks_or_usage(const std::string& name) {
  try {
    return sim::resolve_tasks(name);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

Perturbation perturb_or_usage(const std::string& text) {
  try {
    return Perturbation::parse(text);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

// Parses "A" or "A:B" into a range.
std::pair<double, double> parse_range(const std::string& s, const char* what) {
  auto c = s.find(':');
  auto a = parse_finite(s.substr(0, c));
  auto b = c == std::string::npos ? a : parse_finite(s.substr(c + 1));
  if (!a || !b) throw UsageError(std::string("bad ") + what + " '" + s + "' (write A or A:B, two numbers)");
  return {std::min(*a, *b), std::max(*a, *b)};
}

struct DemosArgs {
  std::string suite = "all", out, perturb = "none", speed = "1", smooth = "0", weak_from;
  double below = 0.9;
  int episodes = 50, workers = 2, size = 64;
  uint64_t seed = 0;
  double noise = 0, noise_rho = 0.7;
  int detour = 0, record_steps = 0;
  bool randomize = false, styles = false;
};

// The tasks of an evaluation report (`sieve eval --json`) whose success rate, over all of
// their cells, is below `below`, in the report's order.
std::vector<std::string> weak_tasks(const std::string& report, double below) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_file(report));
  } catch (const std::exception& e) {
    throw UsageError("--weak-from: cannot read evaluation report '" + report + "': " + e.what());
  }
  if (!j.contains("cells") || !j["cells"].is_array() || j["cells"].empty())
    throw UsageError("--weak-from: '" + report + "' has no cells (write it with `sieve eval --json`)");
  std::vector<std::string> order;
  std::map<std::string, std::pair<long, long>> n;  // task -> episodes, successes
  try {
    for (const auto& c : j["cells"]) {
      std::string t = c.at("task").get<std::string>();
      if (!n.count(t)) order.push_back(t);
      n[t].first += c.at("episodes").get<long>();
      n[t].second += c.at("successes").get<long>();
    }
  } catch (const nlohmann::json::exception& e) {
    throw UsageError("--weak-from: '" + report + "' is not an evaluation report: " + e.what());
  }
  std::vector<std::string> weak;
  for (const auto& t : order)
    if (n[t].first > 0 && static_cast<double>(n[t].second) < below * static_cast<double>(n[t].first)) weak.push_back(t);
  return weak;
}

int run_demos(const DemosArgs& a) {
  std::vector<std::string> tasks;
  std::string suite = a.suite;
  if (!a.weak_from.empty()) {
    if (!(a.below > 0 && a.below <= 1)) throw UsageError("--below must lie in (0, 1]");
    tasks = weak_tasks(a.weak_from, a.below);
    for (const auto& t : tasks) tasks_or_usage(t);
    suite.clear();
    for (const auto& t : tasks) suite += (suite.empty() ? "" : ",") + t;
    std::printf("tasks below %.0f%% in %s: %s\n", 100 * a.below, a.weak_from.c_str(),
                tasks.empty() ? "none, nothing to record" : suite.c_str());
  } else {
    tasks = tasks_or_usage(a.suite);
  }
  Perturbation perturb = perturb_or_usage(a.perturb);
  if (a.episodes < 1) throw UsageError("--episodes must be >= 1");
  if (a.workers < 1) throw UsageError("--workers must be >= 1");
  if (a.size < 8 || a.size > 512) throw UsageError("--size must be 8..512");
  auto speed = parse_range(a.speed, "--speed");
  auto smooth = parse_range(a.smooth, "--smoothness");
  if (speed.first <= 0 || speed.second > 1) throw UsageError("--speed must lie in (0, 1]");
  if (smooth.first < 0 || smooth.second >= 0.96) throw UsageError("--smoothness must lie in [0, 0.95]");
  if (!(a.noise >= 0 && a.noise <= 1)) throw UsageError("--noise must lie in [0, 1]");
  if (!(a.noise_rho >= 0 && a.noise_rho < 1)) throw UsageError("--noise-rho must lie in [0, 1)");
  if (a.detour < 0 || a.detour > 1000) throw UsageError("--detour must be 0..1000 steps");
  if (a.record_steps < 0) throw UsageError("--record-steps must be >= 0");
  make_dirs(a.out);

  std::vector<sim::EpisodeSpec> specs;
  for (const auto& t : tasks)
    for (int i = 0; i < a.episodes; ++i) {
      sim::EpisodeSpec s;
      s.task = t;
      s.seed = a.seed + static_cast<uint64_t>(i);
      s.perturb = perturb;
      s.train_randomize = a.randomize;
      s.exec_noise = a.noise;
      s.exec_noise_rho = a.noise_rho;
      s.record_steps = a.record_steps;
      if (a.detour > 0) {  // its own stream, so the styles below are those of the same seeds without it
        sim::Rng d(s.seed * 104729 + 31);
        s.detour_steps = static_cast<int>(d() % static_cast<uint64_t>(a.detour + 1));
      }
      sim::Rng knob(s.seed * 7919 + 17);
      if (a.styles) {
        s.expert = sim::expert_style(sim::uniform(knob, 0.0, 1.0));
      } else {
        s.expert.speed = sim::uniform(knob, speed.first, speed.second + 1e-12);
        s.expert.smoothness = sim::uniform(knob, smooth.first, smooth.second + 1e-12);
      }
      specs.push_back(s);
    }
  Progress bar("demos", static_cast<long>(tasks.size() * ranks::share(static_cast<size_t>(a.episodes))), !ranks::root());
  std::map<std::string, std::pair<int, int>> counts;  // task -> episodes, successes
  long ok = 0;
  sim::RunOptions opt;
  opt.workers = a.workers;
  opt.image_size = a.size;
  opt.record = true;
  // Each task's file is written as soon as its last episode finishes, and every trace is
  // moved out of the runner's results, so traces are held once and never pile up.
  std::map<std::string, std::vector<std::pair<uint64_t, sim::DemoEpisode>>> by_task;
  auto keep = [&](sim::EpisodeResult& r) {
    auto& c = counts[r.spec.task];
    c.first++;
    c.second += r.success;
    ok += r.success;
    auto& v = by_task[r.spec.task];
    v.emplace_back(r.spec.seed, std::move(r.trace));
    if (static_cast<int>(v.size()) == a.episodes) {
      std::sort(v.begin(), v.end(), [](auto& x, auto& y) { return x.first < y.first; });
      std::vector<sim::DemoEpisode> eps;
      for (auto& p : v) eps.push_back(std::move(p.second));
      sim::write_demo_file(a.out + "/" + r.spec.task + ".demo", eps);
      v.clear();
      v.shrink_to_fit();
    }
  };
  opt.on_episode = [&](sim::EpisodeResult& r) {
    keep(r);
    bar.tick(1, std::to_string(ok) + " ok");
  };
  if (ranks::size() == 1) {
    sim::run_expert_episodes(specs, opt);
  } else {
    // Under mpirun: task by task, episode i of the task runs on rank i % size, and rank 0
    // gathers the task's episodes (only its writer holds them) and writes the same file as
    // one process.
    opt.on_episode = [&](sim::EpisodeResult&) { bar.tick(1, "rank 0's share"); };
    static constexpr char kMagic[9] = "SIEVEDMO";
    for (size_t t0 = 0; t0 < specs.size(); t0 += static_cast<size_t>(a.episodes)) {
      std::vector<sim::EpisodeSpec> mine;
      for (size_t i = 0; i < static_cast<size_t>(a.episodes); ++i)
        if (ranks::mine(i)) mine.push_back(specs[t0 + i]);
      BinaryWriter w(kMagic, 1);
      w.put<uint64_t>(mine.size());
      for (auto& r : sim::run_expert_episodes(mine, opt)) {
        w.put<uint64_t>(r.spec.seed);
        w.put<uint8_t>(r.success ? 1 : 0);
        sim::put_demo_episode(w, r.trace);
      }
      const auto parts = ranks::gather_to_root(w.finish());
      for (size_t k = 0; k < parts.size(); ++k) {  // rank 0 only
        BinaryReader rd(parts[k], kMagic, 1, "rank " + std::to_string(k) + "'s demonstrations");
        const uint64_t n = rd.get<uint64_t>();
        for (uint64_t j = 0; j < n; ++j) {
          sim::EpisodeResult r;
          r.spec = specs[t0];
          r.spec.seed = rd.get<uint64_t>();
          r.success = rd.get<uint8_t>() != 0;
          r.trace = sim::get_demo_episode(rd);
          keep(r);
        }
        if (!rd.at_end()) rd.fail("trailing bytes");
      }
    }
  }
  bar.finish();
  if (!ranks::root()) return 0;
  nlohmann::json summary;
  summary["suite"] = suite;
  summary["tasks"] = nlohmann::json::object();
  if (!a.weak_from.empty()) summary["weak_from"] = {{"report", a.weak_from}, {"below", a.below}};
  summary["seed"] = a.seed;
  summary["perturbation"] = perturb.to_string();
  summary["image_size"] = a.size;
  summary["train_randomize"] = a.randomize;
  if (a.styles)
    summary["styles"] = "w_eff ~ U(0,1) per episode";
  else
    summary["styles"] = {{"speed", a.speed}, {"smoothness", a.smooth}};
  summary["exec_noise"] = a.noise;
  summary["exec_noise_rho"] = a.noise_rho;
  summary["detour"] = a.detour;
  summary["record_steps"] = a.record_steps;
  for (const auto& t : tasks) {
    auto c = counts[t];
    summary["tasks"][t] = {{"episodes", c.first}, {"successes", c.second}, {"file", t + ".demo"}};
    std::printf("%-20s %3d/%3d  %.0f%%\n", t.c_str(), c.second, c.first, 100.0 * c.second / c.first);
  }
  write_file_atomic(a.out + "/summary.json", summary.dump(2) + "\n");
  std::printf("wrote %s/summary.json\n", a.out.c_str());
  return 0;
}

struct RenderArgs {
  std::string task = "button-press", perturb = "none", out;
  uint64_t seed = 0;
  int size = 128;
  bool grid = false;
};

// front | wrist side by side as a BGR image.
cv::Mat views(sim::Env& env, int size) {
  cv::Mat out(size, 2 * size, CV_8UC3);
  for (int c = 0; c < 2; ++c) {
    auto rgb = env.render_camera(c == 0 ? "front" : "wrist", size);
    cv::Mat view(size, size, CV_8UC3, rgb.data());
    cv::Mat bgr;
    cv::cvtColor(view, bgr, cv::COLOR_RGB2BGR);
    bgr.copyTo(out(cv::Rect(c * size, 0, size, size)));
  }
  return out;
}

void write_png(const std::string& path, const cv::Mat& bgr) { image::write_png(path, bgr, image::PixelOrder::kBgr); }

int run_render(const RenderArgs& a) {
  if (a.size < 8 || a.size > 512) throw UsageError("--size must be 8..512");
  if (!a.grid) {
    tasks_or_usage(a.task);
    sim::EnvConfig cfg;
    cfg.render = false;
    cfg.perturb = perturb_or_usage(a.perturb);
    sim::Env env(a.task, cfg);
    env.reset(a.seed);
    write_png(a.out, views(env, a.size));
    std::printf("wrote %s (%s, seed %llu, %s)\n", a.out.c_str(), a.task.c_str(),
                static_cast<unsigned long long>(a.seed), cfg.perturb.to_string().c_str());
    return 0;
  }
  // Contact sheet: one row per task, one column (front|wrist pair) per perturbation kind.
  std::vector<std::string> cols = {"none"};
  for (auto& k : sim::perturb_kind_names()) cols.push_back(k + ":4");
  const auto& tasks = sim::all_task_names();
  const int label = 150, head = 24, cw = 2 * a.size + 6, ch = a.size + 6;
  cv::Mat sheet(head + ch * static_cast<int>(tasks.size()), label + cw * static_cast<int>(cols.size()),
                CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t c = 0; c < cols.size(); ++c)
    cv::putText(sheet, cols[c], {label + static_cast<int>(c) * cw + 4, 17}, cv::FONT_HERSHEY_SIMPLEX,
                0.5, {0, 0, 0}, 1, cv::LINE_AA);
  for (size_t r = 0; r < tasks.size(); ++r) {
    int y = head + static_cast<int>(r) * ch;
    cv::putText(sheet, tasks[r], {4, y + ch / 2}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1, cv::LINE_AA);
    for (size_t c = 0; c < cols.size(); ++c) {
      sim::EnvConfig cfg;
      cfg.render = false;
      cfg.perturb = Perturbation::parse(cols[c]);
      sim::Env env(tasks[r], cfg);
      env.reset(a.seed);
      views(env, a.size).copyTo(sheet(cv::Rect(label + static_cast<int>(c) * cw, y, 2 * a.size, a.size)));
    }
  }
  write_png(a.out, sheet);
  std::printf("wrote %s (%zu tasks x %zu perturbations, seed %llu)\n", a.out.c_str(), tasks.size(),
              cols.size(), static_cast<unsigned long long>(a.seed));
  return 0;
}

CommandRegistrar demos_reg("demos", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<DemosArgs>();
  auto* s = root.add_subcommand("demos", "record scripted-expert demonstrations");
  auto* suite = s->add_option("--suite", a->suite, "mw8, goal, all, a task, or a comma-separated list of these")
                    ->capture_default_str();
  s->add_option("--weak-from", a->weak_from,
                "instead of --suite: the tasks whose success rate in this `sieve eval --json` report is below "
                "--below (none: an empty folder that training reads as no demonstrations)")
      ->excludes(suite);
  s->add_option("--below", a->below, "success-rate threshold for --weak-from")->capture_default_str();
  s->add_option("--episodes", a->episodes, "episodes per task")->capture_default_str();
  s->add_option("--seed", a->seed, "first seed; episode i uses seed+i")
      ->check(kNonNegativeInteger)
      ->capture_default_str();
  s->add_option("--out", a->out, "output folder")->required();
  s->add_option("--workers", a->workers, "worker threads")->capture_default_str();
  s->add_option("--size", a->size, "image size (square)")->capture_default_str();
  s->add_option("--perturb", a->perturb, "perturbation, e.g. light:3,camera:2")->capture_default_str();
  s->add_option("--speed", a->speed, "expert speed A or range A:B in (0,1]")->capture_default_str();
  s->add_option("--smoothness", a->smooth, "expert smoothing A or A:B in [0,0.95]")->capture_default_str();
  s->add_flag("--styles", a->styles,
              "draw a preference w_eff ~ U(0,1) per episode and demonstrate it "
              "(speed 0.35+0.65w, smoothness 0.6(1-w)); overrides --speed/--smoothness");
  s->add_option("--noise", a->noise,
                 "std of noise added to the executed xyz motion (the recorded labels stay the "
                 "expert's clean actions), so demonstrations show recoveries; 0 = none")
      ->capture_default_str();
  s->add_option("--noise-rho", a->noise_rho, "per-step correlation of that noise, [0, 1)")->capture_default_str();
  s->add_option("--detour", a->detour,
                "each episode first executes the expert's motion mirrored left-right for n steps, n drawn "
                "in [0, N] per seed, so the arm heads for the mirror image of its target (the other button "
                "or block in the goal scene) and the clean labels turn it back; 0 = none")
      ->capture_default_str();
  s->add_option("--record-steps", a->record_steps,
                "keep only each episode's first N steps (it still runs to its end, and its success is the "
                "whole episode's): many short openings of many layouts; 0 = every step")
      ->capture_default_str();
  s->add_flag("--randomize", a->randomize, "apply training randomisation (materials, light, camera jitter, paraphrases)");
  return [a] { return run_demos(*a); };
});

CommandRegistrar render_reg("render", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<RenderArgs>();
  auto* s = root.add_subcommand("render", "render the front and wrist views of a task to PNG");
  s->add_option("--task", a->task, "task name")->capture_default_str();
  s->add_option("--seed", a->seed, "initial-state seed")
      ->check(kNonNegativeInteger)
      ->capture_default_str();
  s->add_option("--perturb", a->perturb, "perturbation, e.g. light:3")->capture_default_str();
  s->add_option("--size", a->size, "size of each view")->capture_default_str();
  s->add_option("--out", a->out, "output PNG")->required();
  s->add_flag("--grid", a->grid, "contact sheet of every task under every perturbation kind");
  return [a] { return run_render(*a); };
});

}  // namespace
}  // namespace sieve::app
