// The evaluation grid: tasks x perturbations x keep ratios x preferences x episodes, run in
// headless MuJoCo on N workers, with the papers' metrics — success with 95% Wilson
// intervals, per-objective returns, and per (task, perturbation, keep) the Pareto front over
// preferences with exact hypervolume and expected utility. One implementation, used by
// `sieve eval` and the server's evaluation jobs.
#pragma once
#include <array>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/controller.h"
#include "sim/perturb.h"

namespace sieve::eval {

struct PreferenceSpec {
  std::string label;  // e.g. "carefully" or "0.3,0.7"
  std::array<float, 2> w{0.5f, 0.5f};
};

struct EvalGrid {
  std::vector<std::string> tasks;
  std::vector<sim::Perturbation> perturbations{sim::Perturbation{}};
  std::vector<double> keep_ratios{1.0};
  std::vector<PreferenceSpec> preferences{{"balanced", {0.5f, 0.5f}}};
  int episodes = 10;
  uint64_t seed = 1000000;  // episode i of a cell uses seed + i (held-out from demo seeds)
  int workers = 2;
  int exec_steps = 2;
  policy::Ranking ranking = policy::Ranking::kLearned;
  // Throws std::invalid_argument for an empty or inconsistent grid.
  void validate() const;
  size_t total_episodes() const;
};

// Reference point for hypervolume over (efficiency, safety) episode returns; worse than any
// return the benchmark produces within its horizons.
constexpr std::array<double, 2> kHvReference{-30.0, -30.0};

struct EvalCell {
  std::string task, perturbation;
  double keep_ratio = 1;
  PreferenceSpec preference;
  int episodes = 0, successes = 0;
  double success_rate = 0;
  std::pair<double, double> ci95{0, 1};
  std::array<double, 2> returns{};     // mean efficiency, safety
  std::array<double, 2> returns_sd{};  // their sample standard deviations over the episodes (0 below 2)
  double mean_length = 0, mean_kept_tokens = 0;
  int policy_errors = 0;  // episodes whose (remote) policy call failed: not in episodes or successes
  std::vector<uint64_t> failed_seeds;  // episode seeds that failed, ascending: replay them one by one
};

struct EvalFront {
  std::string task, perturbation;
  double keep_ratio = 1;
  std::vector<std::array<double, 2>> points;  // one per preference (mean returns)
  std::vector<std::string> labels;
  double hypervolume = 0, expected_utility = 0;
};

// The step from one preference to the next in the grid's order, for one perturbation and keep
// ratio, over every task. Episode i of every preference runs on the same seed, so the step is
// measured on pairs: each task's mean of R(to) - R(from) over the episodes both cells finished,
// then the mean over tasks, with its standard error sqrt(sum_t var_t / n_t) / tasks. It is
// narrower than two independent means' error wherever the two preferences' episodes agree.
struct PreferenceStep {
  std::string perturbation;
  double keep_ratio = 1;
  std::string from, to;           // the two preferences' labels
  int pairs = 0, tasks = 0;       // episode pairs in all; tasks with at least one
  std::array<double, 2> mean{};   // efficiency, safety: to minus from
  std::array<double, 2> se{};     // one standard error of each
};

struct EvalReport {
  std::vector<EvalCell> cells;
  std::vector<EvalFront> fronts;
  std::vector<PreferenceStep> steps;  // between neighbouring preferences (none with one preference)
  nlohmann::json policy;  // a remote policy's description and call counts; null for a local one
  int policy_errors() const;
  nlohmann::json to_json() const;
  // Tables shaped like PARL-VLA Table 1 (success by perturbation x keep ratio) and MO-VLA
  // Table 1 (per task: success and returns per preference, hypervolume, expected utility).
  std::string markdown() const;
};

// One finished episode of the grid (for progress reporting and persistence).
struct EvalEpisode {
  size_t cell = 0;  // index into the cells in grid order
  int episode = 0;  // 0-based within the cell
  bool success = false;
  int length = 0;
  std::array<double, 2> returns{};
  double mean_kept = 0;
  bool policy_error = false;  // the policy's call failed; success, length and returns mean nothing
  std::string error;          // what failed, when policy_error
};

// Records one episode's frames (episode videos). step() runs on the worker thread before
// each action, with the episode's Env (thread-affine: render it here) and the visual tokens
// the policy kept for that action; finish() runs once the episode ended, before on_episode.
class EpisodeRecorder {
 public:
  virtual ~EpisodeRecorder() = default;
  virtual void step(sim::Env& env, const std::vector<int>& kept) = 0;
  virtual void finish(const EvalEpisode& e) = 0;
};
// A recorder for episode `episode` of cell `cell`, or nullptr to record nothing. Called on
// the worker threads, so it must be thread-safe.
using RecorderFactory = std::function<std::unique_ptr<EpisodeRecorder>(size_t cell, int episode)>;

// The cell order: task-major, then perturbation, keep ratio, preference.
std::vector<EvalCell> grid_cells(const EvalGrid& g);

// Runs the grid. `done` lists episodes already finished (resumed jobs): they are not run
// again. on_episode is called (serialised) as each new episode finishes; returning true
// from should_stop (polled between episodes) stops early. `record` picks episodes to record.
// With g.workers > 1 the episodes run on worker processes (eval/episode_workers.h),
// or on threads when `record` is set or SIEVE_EPISODE_PROCESSES=0; the report is the same.
EvalReport evaluate(const policy::Policy& policy, const policy::Tokenizer& tok, const EvalGrid& g,
                    const std::vector<EvalEpisode>& done = {},
                    const std::function<void(const EvalEpisode&)>& on_episode = {},
                    const std::function<bool()>& should_stop = {},
                    const RecorderFactory& record = {});

struct RemotePolicy;
struct RemoteInfo;
// evaluate() for a policy behind an HTTP server (eval/remote_policy.h): the episodes run on
// g.workers threads (rendering in process workers), every decision a call to the remote. An
// episode whose call fails after its retries is passed to on_episode with policy_error set
// and counted apart from the task's failures. After p.max_consecutive_errors such episodes
// in a row the run stops with std::runtime_error naming the last error; the episodes
// finished until then have been passed to on_episode. The report's `policy` says which
// remote was evaluated (no credentials) and counts its calls.
EvalReport evaluate_remote(const RemotePolicy& p, const EvalGrid& g, const std::vector<EvalEpisode>& done = {},
                           const std::function<void(const EvalEpisode&)>& on_episode = {},
                           const std::function<bool()>& should_stop = {}, const RecorderFactory& record = {});
// evaluate_remote's episodes `indices` (cell * g.episodes + episode) of g only, with what
// probe_remote(p) answered earlier: a job's work units do not ask the remote again, so a remote
// that died mid-job shows as policy errors of its episodes. Policy errors in a row are not
// counted here (the caller counts them across its units).
void run_remote_episodes(const RemotePolicy& p, const RemoteInfo& info, const EvalGrid& g,
                         const std::vector<size_t>& indices, const std::function<void(const EvalEpisode&)>& on_episode,
                         const std::function<bool()>& should_stop = {}, const RecorderFactory& record = {});

// Runs chosen episodes of grids, call after call, on workers kept between calls: the server's
// job runner runs each work unit it claims (a cell's next few episodes) through one executor,
// so a unit costs neither a process start nor a policy reload. Episodes are those evaluate()
// would run for the same indices, with the same outcomes. Not thread-safe; the policy and
// tokenizer must outlive it.
class EpisodeExecutor {
 public:
  EpisodeExecutor(const policy::Policy& policy, const policy::Tokenizer& tok, int workers);
  ~EpisodeExecutor();
  EpisodeExecutor(const EpisodeExecutor&) = delete;
  EpisodeExecutor& operator=(const EpisodeExecutor&) = delete;
  // Runs the episodes `indices` (cell * g.episodes + episode) of g, on_episode, should_stop and
  // record as for evaluate(). Throws std::invalid_argument for an index outside the grid.
  void run(const EvalGrid& g, const std::vector<size_t>& indices,
           const std::function<void(const EvalEpisode&)>& on_episode,
           const std::function<bool()>& should_stop = {}, const RecorderFactory& record = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A training run's closing evaluation: evaluate() with a progress bar (unless quiet), the
// report written atomically to json_path.
EvalReport evaluate_to_json(const policy::Policy& policy, const policy::Tokenizer& tok, const EvalGrid& g,
                            const std::string& json_path, bool quiet);

// Aggregates finished episodes into cells and fronts (also for partial results).
EvalReport summarize(const EvalGrid& g, const std::vector<EvalEpisode>& episodes);

// Fills a front's hypervolume (reference kHvReference) and expected utility (50 equally spaced
// weights) from its points, over their Pareto-optimal subset.
void score_front(EvalFront& f);

// Successes summed over the cells of an evaluation report (`sieve eval --json`);
// std::runtime_error naming the file if it is not one.
long report_successes(const std::string& path);
// The same over a report already read (nlohmann::json's exceptions if it is not one).
long report_successes(const nlohmann::json& report);

// One front per (task, perturbation, keep ratio) from the cells of several evaluation reports
// (EvalReport::to_json, as `sieve eval --json` writes them), each named for the labels
// ("NAME:preference"): the combined front of, e.g., single-objective baselines. Throws
// std::invalid_argument naming the report that is not one.
std::vector<EvalFront> join_fronts(const std::vector<std::pair<std::string, nlohmann::json>>& reports);

}  // namespace sieve::eval
