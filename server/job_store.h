// Where evaluation jobs live: each job's grid and status, and every finished episode.
// JobStore is the small interface the job runner and the HTTP routes use, so that a shared
// database server can later stand behind several server replicas; SqliteJobStore is the
// embedded implementation (one SQLite file under the data directory, or in memory).
//
// Every change is one transaction, so a SIGKILL leaves either the old state or the new one.
// Thread-safety: every method of SqliteJobStore may be called from any thread.
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "eval/eval.h"

namespace sieve::server {

// One job as stored. grid_json is the normalised grid (see eval_jobs.h).
struct JobRecord {
  std::string id;        // "e-<hex>"
  std::string name;      // the user's label, may be empty
  std::string status;    // queued | running | done | cancelled | failed
  std::string created;   // ISO-8601 UTC
  std::string started;   // "" until the job first runs
  std::string finished;  // "" until done, cancelled or failed
  std::string error;     // "" unless failed
  std::string grid_json;
  int64_t total = 0;     // episodes in the grid
  int64_t done = 0;      // finished episodes stored (filled by get() and list())
};

// One finished episode. n = cell * episodes_per_cell + episode, unique within a job.
struct EpisodeRecord {
  int64_t n = 0;
  eval::EvalEpisode episode{};
  double seconds = 0;  // wall time of the episode
  bool video = false;
};

class JobStore {
 public:
  virtual ~JobStore() = default;
  // Adds a new job (its id must be new; std::runtime_error otherwise).
  virtual void create(const JobRecord& job) = 0;
  // Every job, newest first.
  virtual std::vector<JobRecord> list() = 0;
  virtual std::optional<JobRecord> get(const std::string& id) = 0;
  // Sets the status; a non-empty started/finished/error is stored with it (empty keeps the
  // stored value). Returns false for an unknown id.
  virtual bool set_status(const std::string& id, const std::string& status, const std::string& started = "",
                          const std::string& finished = "", const std::string& error = "") = 0;
  // Stores a finished episode. Returns false (and changes nothing) if that (cell, episode)
  // of the job is already stored, so a resumed job never counts an episode twice.
  virtual bool append_episode(const std::string& id, const EpisodeRecord& e) = 0;
  // The job's finished episodes, in n order.
  virtual std::vector<EpisodeRecord> episodes(const std::string& id) = 0;
  // Notes that episode n of the job has a video. Returns false if no such episode.
  virtual bool mark_video(const std::string& id, int64_t n) = 0;
};

// Opens (creating if needed) the SQLite database at `path`, or an in-memory one for "" or
// ":memory:". WAL journal, busy timeout, schema version checked. Throws std::runtime_error
// naming the file on failure or on a database written by a newer schema.
std::unique_ptr<JobStore> open_sqlite_store(const std::string& path);

// Where a server's evaluation jobs live: the store and the folder for episode videos.
struct JobStorage {
  std::shared_ptr<JobStore> store;
  std::string video_dir;       // "" if no folder could be made (jobs then record no videos)
  bool video_dir_temporary = false;  // made for this process; its owner removes it on exit
};

// The job storage of a server: with a data dir, D/jobs.sqlite and D/videos (the folder is
// created); without one, an in-memory database and a fresh folder under $TMPDIR (or /tmp).
// Throws std::runtime_error if the data dir or the database cannot be opened.
JobStorage open_job_storage(const std::string& data_dir);

// The schema version this build writes (SQLite's user_version).
constexpr int kJobStoreSchemaVersion = 2;

}  // namespace sieve::server
