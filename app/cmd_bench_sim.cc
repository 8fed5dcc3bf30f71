// `sieve bench sim`: the benchmark's own figures — expert success per task, render time per
// frame, physics step time, and episodes/s and CPU-s per episode with 1 worker, N threads and
// N worker processes. A program that
// prints figures and JSON, not a test.
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>

#include "app/cli.h"
#include "app/side_by_side.h"
#include "common/files.h"
#include "common/progress.h"
#include "sim/runner.h"

namespace sieve::app {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

struct BenchSimArgs {
  std::string suite = "all", json, speed = "1";
  int episodes = 100, workers = 2, frames = 300, rounds = 1;
  double speed_value = 1.0, smoothness = 0.0;
};

std::vector<sim::EpisodeSpec> specs_for(const std::vector<std::string>& tasks, int n, double speed,
                                        double smooth) {
  std::vector<sim::EpisodeSpec> specs;
  for (auto& t : tasks)
    for (int i = 0; i < n; ++i) {
      sim::EpisodeSpec s;
      s.task = t;
      s.seed = 1000 + i;
      s.expert.speed = speed;
      s.expert.smoothness = smooth;
      specs.push_back(s);
    }
  return specs;
}

int run_bench_sim(const BenchSimArgs& a) {
  std::vector<std::string> tasks;
  try {
    tasks = sim::resolve_tasks(a.suite);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (a.episodes < 1 || a.workers < 1 || a.frames < 1 || a.rounds < 1)
    throw UsageError("--episodes, --workers, --frames and --rounds must be >= 1");
  if (!(a.speed_value > 0 && a.speed_value <= 1)) throw UsageError("--speed must lie in (0, 1]");
  if (!(a.smoothness >= 0 && a.smoothness <= 0.95)) throw UsageError("--smoothness must lie in [0, 0.95]");
  nlohmann::json out;
  auto factory = [] { return std::make_unique<sim::ExpertController>(); };

  // 1. Expert success on seeded initial states (state only, no rendering).
  {
    sim::RunOptions opt;
    opt.workers = a.workers;
    opt.render = false;
    auto specs = specs_for(tasks, a.episodes, a.speed_value, a.smoothness);
    Progress bar("experts", static_cast<long>(specs.size()));
    opt.on_episode = [&](const sim::EpisodeResult&) { bar.tick(); };
    auto res = sim::run_episodes(specs, factory, opt);
    bar.finish();
    std::printf("expert success (%d seeds per task, speed %.2f, smoothness %.2f)\n", a.episodes,
                a.speed_value, a.smoothness);
    std::printf("  %-20s %8s %8s %10s %10s\n", "task", "success", "length", "R_eff", "R_safe");
    for (auto& t : tasks) {
      int n = 0, ok = 0;
      double len = 0, re = 0, rs = 0;
      for (auto& r : res)
        if (r.spec.task == t) {
          ++n;
          ok += r.success;
          len += r.length;
          re += r.returns[0];
          rs += r.returns[1];
        }
      std::printf("  %-20s %7.1f%% %8.1f %10.2f %10.2f\n", t.c_str(), 100.0 * ok / n, len / n,
                  re / n, rs / n);
      out["experts"][t] = {{"episodes", n}, {"successes", ok}, {"mean_length", len / n},
                           {"mean_return_efficiency", re / n}, {"mean_return_safety", rs / n}};
    }
  }

  // 2. Render time per frame and physics step time, one thread.
  {
    sim::EnvConfig cfg;
    cfg.render = false;
    sim::Env env(tasks[0], cfg);
    env.reset(1);
    for (int size : {64, 128, 256}) {
      env.render_camera("front", size);  // warm-up
      auto t0 = Clock::now();
      for (int i = 0; i < a.frames; ++i) env.render_camera(i % 2 ? "front" : "wrist", size);
      double ms = 1000.0 * seconds_since(t0) / a.frames;
      std::printf("render %dx%d: %.3f ms/frame (%.0f frames/s)\n", size, size, ms, 1000.0 / ms);
      out["render_ms"][std::to_string(size)] = ms;
    }
    const int steps = 20000;
    auto t0 = Clock::now();
    for (int i = 0; i < steps; ++i) mj_step(env.model(), env.data());
    double us = 1e6 * seconds_since(t0) / steps;
    std::printf("physics mj_step (%s): %.2f us; env step = %d mj_steps\n", tasks[0].c_str(), us,
                sim::kFrameSkip);
    out["mj_step_us"] = us;
  }

  // 3. Expert episodes with both cameras rendered at 64x64 every step: 1 worker, N threads
  // (rendering through render worker processes) and N worker processes, side by side.
  {
    auto specs = specs_for(tasks, std::max(2, 16 / static_cast<int>(tasks.size())), a.speed_value, a.smoothness);
    std::printf("expert episodes with 2x64x64 rendering every step (%zu episodes):\n", specs.size());
    auto produced = [&](const WorkerRun& r) {
      sim::RunOptions opt;
      opt.workers = r.workers;
      opt.render = true;
      opt.lazy_images = false;  // the expert never looks: render every step, as the label says
      opt.image_size = 64;
      std::string fingerprint;
      for (const auto& e : sim::run_expert_episodes(specs, opt))
        fingerprint += std::to_string(e.length) + " " + std::to_string(e.returns[0]) + " " +
                       std::to_string(e.returns[1]) + "\n";
      return fingerprint;
    };
    out["episodes"] = time_side_by_side(worker_runs(a.workers), a.rounds, static_cast<double>(specs.size()), produced);
  }
  if (!a.json.empty()) {
    write_file_atomic(a.json, out.dump(2) + "\n");
    std::printf("wrote %s\n", a.json.c_str());
  }
  return 0;
}

CommandRegistrar bench_sim_reg("bench sim", [](CLI::App& bench) -> CommandFn {
  auto a = std::make_shared<BenchSimArgs>();
  auto* s = bench.add_subcommand("sim", "expert success, render and physics timings, episodes/min");
  s->add_option("--suite", a->suite, "mw8, goal, all, a task, or a comma-separated list of these")->capture_default_str();
  s->add_option("--episodes", a->episodes, "seeded episodes per task for expert success")->capture_default_str();
  s->add_option("--workers", a->workers, "workers of the parallel runs")->capture_default_str();
  s->add_option("--rounds", a->rounds, "times the episode runs take turns (figures are medians)")->capture_default_str();
  s->add_option("--speed", a->speed_value, "expert speed (0,1]")->capture_default_str();
  s->add_option("--smoothness", a->smoothness, "expert smoothing [0,0.95]")->capture_default_str();
  s->add_option("--frames", a->frames, "frames per render timing")->capture_default_str();
  s->add_option("--json", a->json, "write the figures as JSON");
  return [a] { return run_bench_sim(*a); };
});

}  // namespace
}  // namespace sieve::app
