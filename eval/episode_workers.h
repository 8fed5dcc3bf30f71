// Evaluation episodes and the processes that run them. An EpisodeJob names one episode of a
// grid cell (task, perturbation, token budget, preference, seed); an EpisodeRunner runs jobs
// on the calling thread with its own Envs and controller. Episode worker processes are the
// way to use several cores: each is a fresh exec of this binary that owns its MuJoCo data, its
// OSMesa context and a copy of the policy, and renders in process with no lock; only jobs go
// in and outcomes come out (one JSON line each way over a socket pair). A worker that dies is
// reported with the episode it was running and restarted; its episode runs again elsewhere,
// so no episode is lost or counted twice. Outcomes depend on the job alone, so the worker
// count never changes a result.
//
// SIEVE_EPISODE_PROCESSES=0 runs workers as threads instead (rendering through
// sim/render_process.h), as before.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "eval/controller.h"
#include "policy/policy.h"
#include "policy/tokenizer.h"
#include "sim/env.h"

namespace sieve::eval {

class EpisodeRecorder;

// One evaluation episode.
struct EpisodeJob {
  std::string task, perturbation;  // perturbation as Perturbation::to_string() writes it
  double keep_ratio = 1.0;
  std::array<float, 2> preference{0.5f, 0.5f};
  int exec_steps = 2;
  policy::Ranking ranking = policy::Ranking::kLearned;
  uint64_t seed = 0;
};

// What an episode gave.
struct EpisodeOutcome {
  bool success = false;
  int length = 0;
  std::array<double, 2> returns{};  // efficiency, safety
  double mean_kept = 0;             // visual tokens kept per forward
};

// Runs jobs one after another on the calling thread (Envs are cached per task and
// perturbation). Thread-affine; the policy and tokenizer must outlive it.
class EpisodeRunner {
 public:
  EpisodeRunner(const policy::Policy& policy, const policy::Tokenizer& tok);
  // rec (optional) sees every step's Env and kept tokens (episode videos).
  EpisodeOutcome run(const EpisodeJob& job, EpisodeRecorder* rec = nullptr);

 private:
  const policy::Policy& policy_;
  PolicyController ctl_;
  std::map<std::string, std::unique_ptr<sim::Env>> envs_;
};

// Whether evaluation workers beyond the first are processes (SIEVE_EPISODE_PROCESSES unset
// or not "0").
bool episode_processes_enabled();
// Overrides SIEVE_EPISODE_PROCESSES for this process (benchmarks compare the two).
void set_episode_processes(bool on);

// Runs jobs on `workers` episode worker processes that load the policy and tokenizer from
// the checkpoint at ckpt_path. on_done(i, outcome) runs on the calling thread, once per job
// i, in the order jobs finish. should_stop (optional) is asked before each job is handed out:
// once it says true no new job starts and the running ones finish. A worker that dies is
// restarted and its job runs again (a job whose worker dies 3 times ends the run with
// std::runtime_error naming the episode); an exception inside a worker, or a reply that does
// not parse, ends the run with std::runtime_error carrying the message and the episode.
void run_in_worker_processes(const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs, int workers,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop = {});

// The process ids of the episode workers now running (tests kill one to check recovery).
std::vector<int> episode_worker_pids();

}  // namespace sieve::eval
