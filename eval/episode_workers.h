// Evaluation episodes and the processes that run them. An EpisodeJob names one episode of a
// grid cell (task, perturbation, token budget, preference, seed); an EpisodeRunner runs jobs
// on the calling thread with its own Envs and controller. Several cores are used through a
// pool of worker processes (common/worker_pool.h): each owns its MuJoCo data, its OSMesa
// context and a copy of the policy, loaded from a checkpoint file the jobs name, and renders
// in process with no lock. Outcomes depend on the job alone, so the worker count never
// changes a result. Without worker processes (SIEVE_EPISODE_PROCESSES=0) workers are threads
// that render through sim/render_process.h.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/pool_kind.h"
#include "eval/controller.h"
#include "eval/remote_policy.h"
#include "policy/checkpoint.h"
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
  bool policy_error = false;        // a remote policy's call failed: no verdict on the task
  std::string error;                // what failed, when policy_error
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

// EpisodeRunner's twin for a policy behind an HTTP server (eval/remote_policy.h): frames of
// the remote's image size; a call that fails after its retries ends the episode as a
// policy error (EpisodeOutcome::policy_error) instead of throwing.
class RemoteEpisodeRunner {
 public:
  RemoteEpisodeRunner(const RemotePolicy& p, const RemoteInfo& info, RemoteStats& stats);
  EpisodeOutcome run(const EpisodeJob& job, const std::string& preference_label, EpisodeRecorder* rec = nullptr);

 private:
  RemoteInfo info_;
  RemoteController ctl_;
  std::map<std::string, std::unique_ptr<sim::Env>> envs_;
};

// The policy as a checkpoint file for worker processes to load, under a name no other file
// has had (workers reload when a job names another file); removed with the object.
class PolicyFile {
 public:
  PolicyFile(const policy::Policy& p, const policy::Tokenizer& tok);
  ~PolicyFile();
  PolicyFile(const PolicyFile&) = delete;
  PolicyFile& operator=(const PolicyFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// In a worker process: the policy of the checkpoint at path, loaded when a job first names
// the file and kept until one names another. `generation` changes with every load, so that
// what a job kind built on the policy knows when to rebuild.
struct WorkerPolicy {
  std::unique_ptr<policy::Checkpoint> ck;
  std::unique_ptr<policy::Policy> pol;
  long generation = 0;
};
const WorkerPolicy& worker_policy(const std::string& path);

// The worker's side of a job kind that runs on a policy (evaluation episodes, GRPO rollouts,
// stage-II collection): the request starts with a checkpoint file's path, whose policy
// (worker_policy) serve gets with the rest of the request; OpenMP is kept to one thread in the
// worker. Jobs of such a kind are made by policy_job().
using PolicyServe = std::function<void(const WorkerPolicy& wp, BinaryReader& request, BinaryWriter& reply)>;
PoolJobKind::Serve on_worker_policy(PolicyServe serve);
// A job of a kind served by on_worker_policy: the policy file's path, then the fields put writes.
PoolJob policy_job(const PoolJobKind& kind, const std::string& ckpt_path, const std::function<void(BinaryWriter&)>& put,
                   std::string name);

// Runs jobs on `workers` worker processes (common/worker_pool.h) that load the policy and
// tokenizer from the checkpoint at ckpt_path. on_done(i, outcome) runs on the calling thread,
// once per job i, in the order jobs finish. should_stop (optional) is asked before each job is
// handed out: once it says true no new job starts and the running ones finish. A worker that
// dies is restarted and its job runs again (a job whose worker dies 3 times ends the run with
// std::runtime_error naming the episode); an exception inside a worker ends the run with
// std::runtime_error carrying the message and the episode.
void run_in_worker_processes(const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs, int workers,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop = {});
// The same on a pool the caller keeps between calls: no process start, and no policy reload
// while ckpt_path names the same file.
void run_in_worker_processes(WorkerPool& pool, const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop = {});

}  // namespace sieve::eval
