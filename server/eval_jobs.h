// Evaluation jobs over HTTP: the request's grid (parsed and normalised), the job runner that
// runs grids with eval::evaluate (the implementation `sieve eval` uses) on low-priority
// worker threads, persistence of every finished episode through a JobStore, resume after a
// restart, cancellation, progress with an ETA, episode videos, and the JSON and CSV answers.
//
// Thread-safety: every public method of JobRunner may be called from any thread.
#pragma once
#include <atomic>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <thread>

#include "eval/eval.h"
#include "eval/remote_policy.h"
#include "server/engine.h"
#include "server/job_store.h"

namespace sieve::server {

// A job's grid as submitted: the evaluation grid plus the video settings.
struct JobSpec {
  std::string name;
  eval::EvalGrid grid;
  int videos = 0;               // episodes per cell to record (the first ones)
  bool video_failures = false;  // and every episode that fails (recorded, kept only if it failed)
  bool overlay = false;         // kept-token overlay on the videos
  // A remote policy (eval/remote_policy.h) instead of the server's own model. Its headers and
  // URL query (credentials) stay in this process's memory: the stored grid has neither.
  std::optional<eval::RemotePolicy> policy;
  bool policy_credentials = false;  // read back from a stored grid: it had headers or a URL query
};

// Limits of one job's grid.
constexpr int kMaxEpisodesPerCell = 200;
constexpr size_t kMaxGridEpisodes = 20000;
constexpr size_t kMaxGridAxis = 32;  // entries per list (perturbations, keep ratios, preferences)

// Parses a POST /v1/evaluations body. Throws ApiError 400 for malformed JSON, wrong types and
// unknown fields, 422 for a grid that is well-formed but invalid (unknown task or suite,
// bad perturbation, keep ratio or preference, episodes out of range, too large).
JobSpec parse_job_request(const std::string& body);
// The normalised grid: {tasks, perturbations, keep_ratios, preferences [{label, w}], episodes,
// seed, videos, video_failures, overlay, exec_steps, policy?}; job_spec_from_json reads it back (resumed
// jobs). "policy" is eval::describe_remote's (no credentials) plus "credentials": whether the
// submitted policy had headers or a URL query, which job_spec_from_json cannot restore.
nlohmann::json job_spec_to_json(const JobSpec& s);
JobSpec job_spec_from_json(const std::string& name, const std::string& grid_json);

// Results in the shape of the API (cells and fronts; see api/openapi.yaml).
nlohmann::json results_json(const eval::EvalReport& r);
// One CSV row per cell, with a header.
std::string results_csv(const eval::EvalReport& r);

struct RunnerOptions {
  int workers = 1;          // lanes: each claims work units and runs their episodes in its own process
  size_t max_queued = 16;   // jobs waiting to run before POST answers 429
  int nice = 10;            // niceness of the job threads (never starve /v1/act and health)
  std::string video_dir;    // videos go to <video_dir>/<job>/<n>.webm
  int video_size = 128;     // pixels per view in the videos
  double lease_s = 30;      // a claimed unit's lease, renewed every heartbeat_s while it runs
  double heartbeat_s = 1;   // renewals, and how soon a cancel made on another replica is seen
  std::string replica;      // this process's name in the store ("": host-pid-random)
  // Observers (the server's /metrics): the seconds of each claim that got a unit, and the
  // events job_units_finished, job_units_freed and job_episodes_duplicate (an episode some
  // replica had stored already: it ran twice).
  std::function<void(double)> on_claim;
  std::function<void(const std::string&)> on_event;
};

// The job runner: `workers` lanes, each a thread that claims the next work unit (a cell's
// next few episodes; job_store.h) from the store, runs it through its own
// eval::EpisodeExecutor (a worker process that keeps the policy loaded; threads when the unit
// records videos), stores each episode as it finishes and frees the unit. A heartbeat thread
// renews the leases and stops the lanes whose job was cancelled or failed, here or on another
// replica. With a shared store (PostgreSQL) several server processes run one job's units at
// once; with SQLite one server owns the file and frees every lease when it starts.
class JobRunner {
 public:
  // Jobs the store holds as queued or running (an earlier process stopped or was killed)
  // run again, oldest first, once a model is attached.
  JobRunner(std::shared_ptr<JobStore> store, RunnerOptions opt);
  ~JobRunner();  // stop()
  JobRunner(const JobRunner&) = delete;
  JobRunner& operator=(const JobRunner&) = delete;

  // Hands over the loaded model; the lanes start claiming work.
  void attach(std::shared_ptr<Engine> engine);
  // Stores a new queued job and returns it. ApiError 429 when max_queued jobs wait.
  JobRecord submit(const JobSpec& spec);
  // Cancels a queued or running job (running units stop between episodes, on every replica).
  // Returns the job (its final status if it had already ended); nullopt for an unknown id.
  std::optional<JobRecord> cancel(const std::string& id);
  // The job object (results included when with_results); nullopt for an unknown id.
  std::optional<nlohmann::json> job_json(const std::string& id, bool with_results);
  // Every job, newest first, without results.
  nlohmann::json list_json();
  // {"episodes": [...]} of a job; nullopt for an unknown id.
  std::optional<nlohmann::json> episodes_json(const std::string& id);
  // CSV of a job's results; nullopt for an unknown id.
  std::optional<std::string> results_csv(const std::string& id);
  // Path of episode n's video, "" when the job or the video does not exist.
  std::string video_path(const std::string& id, int64_t n);
  // Stops the lanes: running units stop between episodes and are freed, their jobs left
  // for this or another process to finish. Idempotent.
  void stop();

  // Jobs with work that no replica holds (queued, or running with a free unit).
  size_t queued() const;
  JobStore& store() { return *store_; }
  const std::string& replica() const { return opt_.replica; }

 private:
  struct Lane {
    std::thread thread;
    std::string job;                 // the job of the unit it runs; "" when idle (under mu_)
    std::atomic<bool> cancel{false};
  };
  void lane_loop(Lane& lane);
  void heartbeat_loop();
  void run_unit(Lane& lane, const WorkUnit& u, const Engine& engine, eval::EpisodeExecutor& exec);
  void stop_lanes_of(const std::string& job);  // under mu_
  nlohmann::json to_json(const JobRecord& j, bool with_results);

  std::shared_ptr<JobStore> store_;
  RunnerOptions opt_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::shared_ptr<Engine> engine_;
  // Remote policies' URLs with their queries and their headers, by job id (never stored).
  std::map<std::string, std::pair<std::string, std::vector<std::pair<std::string, std::string>>>> secrets_;
  // Remote jobs, by id: the remote's answer to the first probe, and the job's policy errors
  // in a row (across its units, in this process).
  std::map<std::string, eval::RemoteInfo> remote_info_;
  std::map<std::string, int> error_streak_;
  std::vector<std::unique_ptr<Lane>> lanes_;
  std::thread heartbeat_;
  std::atomic<bool> stopping_{false};  // written under mu_, polled between episodes
  std::atomic<bool> released_{false};  // stop() freed this replica's leases
};

}  // namespace sieve::server
