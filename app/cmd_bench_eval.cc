// `sieve bench eval`: evaluation episodes per second and CPU seconds per episode of a policy
// over every task, with 1 worker and with N as threads and as episode worker processes, side
// by side in one run, and whether all three gave the same results. A program that prints
// figures and JSON, not a test.

#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "app/cli.h"
#include "app/side_by_side.h"
#include "common/files.h"
#include "common/paths.h"
#include "eval/episode_workers.h"
#include "eval/eval.h"
#include "policy/checkpoint.h"
#include "sim/task.h"

extern char** environ;

namespace sieve::app {
namespace {

struct BenchEvalArgs {
  std::string model, suite = "all", json;
  int episodes = 4, workers = 2, rounds = 1;
  double keep = 0.5;
  uint64_t seed = 5000000;
};

// `workers` separate `sieve eval --workers 1` programs, started together, each over its share
// of every task's episodes (the same episodes as the grid's, split by seed), waited for.
void separate_runs(const std::string& model, const BenchEvalArgs& a, int workers) {
  const std::string dir = make_temp_dir("sieve-bench-eval-");
  std::vector<pid_t> pids;
  for (int i = 0; i < workers; ++i) {
    const int first = a.episodes * i / workers, count = a.episodes * (i + 1) / workers - first;
    if (count == 0) continue;
    std::vector<std::string> args = {"sieve", "eval", "--model", model, "--suite", a.suite, "--episodes",
                                     std::to_string(count), "--seed", std::to_string(a.seed + first), "--keep",
                                     std::to_string(a.keep), "--workers", "1", "--json",
                                     dir + "/part" + std::to_string(i) + ".json"};
    std::vector<char*> argv;
    for (auto& x : args) argv.push_back(x.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
    pid_t pid = 0;
    const int rc = posix_spawn(&pid, "/proc/self/exe", &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) throw std::runtime_error(std::string("cannot start a separate run: ") + std::strerror(rc));
    pids.push_back(pid);
  }
  bool ok = true;
  for (pid_t pid : pids) {
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    ok = ok && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  }
  std::filesystem::remove_all(dir);
  if (!ok) throw std::runtime_error("a separate `sieve eval` run failed");
}

int run_bench_eval(const BenchEvalArgs& a) {
  if (a.episodes < 1 || a.workers < 2 || a.workers > 64 || a.rounds < 1 || a.rounds > 100)
    throw UsageError("--episodes must be >= 1, --workers 2..64, --rounds 1..100");
  const std::string path = a.model.empty() ? sieve_path("models/default.ckpt") : a.model;
  policy::Checkpoint ck;
  try {
    ck = policy::load_checkpoint(path);
  } catch (const std::exception& e) {
    throw UsageError(e.what());
  }
  const policy::Policy pol = ck.make_policy();
  eval::EvalGrid g;
  try {
    g.tasks = sim::resolve_tasks(a.suite);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  g.keep_ratios = {a.keep};
  g.episodes = a.episodes;
  g.seed = a.seed;
  const double n = static_cast<double>(g.total_episodes());
  std::printf("sieve bench eval: %s, %zu tasks x %d episodes, keep %.2f, seed %llu\n", path.c_str(), g.tasks.size(),
              a.episodes, a.keep, static_cast<unsigned long long>(a.seed));
  nlohmann::json out = {{"model", path}, {"episodes", n}, {"keep_ratio", a.keep}, {"seed", a.seed}};
  auto produced = [&](const WorkerRun& r) {
    if (r.separate) {
      separate_runs(path, a, r.workers);
      return std::string();
    }
    g.workers = r.workers;
    return eval::evaluate(pol, ck.tokenizer, g).to_json().dump();
  };
  std::vector<WorkerRun> runs_to_time = worker_runs(a.workers);
  runs_to_time.push_back({std::to_string(a.workers) + " separate", a.workers, false, true});
  nlohmann::json runs = time_side_by_side(runs_to_time, a.rounds, n, produced);
  const bool same = runs["identical"].get<bool>();
  out.update(runs);
  if (!a.json.empty()) {
    write_file_atomic(a.json, out.dump(2) + "\n");
    std::printf("wrote %s\n", a.json.c_str());
  }
  return same ? 0 : 1;
}

CommandRegistrar bench_eval_reg("bench eval", [](CLI::App& bench) -> CommandFn {
  auto a = std::make_shared<BenchEvalArgs>();
  auto* s = bench.add_subcommand("eval", "evaluation episodes/s and CPU-s per episode at 1 and N workers");
  s->add_option("--model", a->model, "checkpoint (default models/default.ckpt)");
  s->add_option("--suite", a->suite, "mw8, goal, all, a task, or a comma-separated list of these")->capture_default_str();
  s->add_option("--episodes", a->episodes, "episodes per task")->capture_default_str();
  s->add_option("--workers", a->workers, "workers of the parallel runs (2..64)")->capture_default_str();
  s->add_option("--rounds", a->rounds, "times the three runs take turns (figures are medians)")->capture_default_str();
  s->add_option("--keep", a->keep, "keep ratio")->capture_default_str();
  s->add_option("--seed", a->seed, "first episode seed")->capture_default_str()->check(kNonNegativeInteger);
  s->add_option("--json", a->json, "write the figures as JSON");
  return [a] { return run_bench_eval(*a); };
});

}  // namespace
}  // namespace sieve::app
