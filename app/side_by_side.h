// Benchmarks that compare one worker, N threads and N worker processes side by side
// (`sieve bench sim`, `sieve bench eval`). The runs take turns, round after round (1, N
// threads, N processes, 1, ...), so a slow spell of a shared machine falls on all of them, and
// each run's figure is the median of its rounds.
#pragma once
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "app/cli.h"
#include "common/worker_pool.h"

namespace sieve::app {

struct WorkerRun {
  std::string name;
  int workers;
  bool processes;
  // N separate one-worker programs over a share of the work each, sharing nothing: the most
  // N workers can give on this machine, whatever the design. Not compared for identity.
  bool separate = false;
};

inline std::vector<WorkerRun> worker_runs(int n) {
  return {{"1 worker", 1, false}, {std::to_string(n) + " threads", n, false}, {std::to_string(n) + " processes", n, true}};
}

inline double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n == 0 ? 0 : n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Runs work(run) for every run, `rounds` times in turn; work returns what the run produced
// (results that must be the same for every run but a separate one). Prints one line per run and round, then the
// medians; returns the figures as JSON, with "identical" telling whether every run produced
// the same. `episodes` is the episodes each call runs.
inline nlohmann::json time_side_by_side(const std::vector<WorkerRun>& runs, int rounds, double episodes,
                                        const std::function<std::string(const WorkerRun&)>& work) {
  std::vector<std::vector<double>> wall(runs.size()), cpu(runs.size());
  std::string first;
  bool same = true;
  for (int round = 0; round < rounds; ++round)
    for (size_t i = 0; i < runs.size(); ++i) {
      set_worker_processes(runs[i].processes);
      const double cpu0 = cpu_seconds();
      const auto t0 = std::chrono::steady_clock::now();
      const std::string produced = work(runs[i]);
      const double w = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const double c = cpu_seconds() - cpu0;
      if (round == 0 && i == 0) first = produced;
      if (!runs[i].separate) same = same && produced == first;
      wall[i].push_back(w);
      cpu[i].push_back(c);
      std::printf("  round %d  %-12s %6.2f s  %5.2f episodes/s  %.3f CPU-s/episode\n", round + 1, runs[i].name.c_str(), w,
                  episodes / w, c / episodes);
      std::fflush(stdout);
    }
  nlohmann::json out = {{"rounds", rounds}, {"episodes", episodes}, {"runs", nlohmann::json::array()}};
  const double base = median_of(wall[0]);
  std::printf("  median of %d round(s):\n", rounds);
  for (size_t i = 0; i < runs.size(); ++i) {
    const double w = median_of(wall[i]), c = median_of(cpu[i]);
    std::vector<double> ratio;  // round by round against that round's 1 worker
    for (int r = 0; r < rounds; ++r) ratio.push_back(wall[0][r] / wall[i][r]);
    std::printf("  %-12s %6.2f s  %5.2f episodes/s  %.3f CPU-s/episode  %.2fx of 1 worker (rounds %.2f..%.2fx)\n",
                runs[i].name.c_str(), w, episodes / w, c / episodes, base / w,
                *std::min_element(ratio.begin(), ratio.end()), *std::max_element(ratio.begin(), ratio.end()));
    out["runs"].push_back({{"name", runs[i].name}, {"workers", runs[i].workers}, {"processes", runs[i].processes},
                           {"seconds", w}, {"episodes_per_s", episodes / w}, {"cpu_s_per_episode", c / episodes},
                           {"speedup", base / w}, {"speedup_per_round", ratio}, {"seconds_per_round", wall[i]},
                           {"cpu_s_per_round", cpu[i]}});
  }
  std::printf("  results identical across the runs: %s\n", same ? "yes" : "NO");
  out["identical"] = same;
  return out;
}

}  // namespace sieve::app
