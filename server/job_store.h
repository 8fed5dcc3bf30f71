// Where evaluation jobs live: each job's grid and status, and every finished episode.
// JobStore is the interface the job runner and the HTTP routes use. SqliteJobStore is the
// embedded default (one SQLite file under the data directory, or in memory, for one server);
// PgJobStore (job_store_pg.cc) is a PostgreSQL database that several server replicas share,
// their work claimed unit by unit with SELECT .. FOR UPDATE SKIP LOCKED under expiring leases.
//
// Every change is one transaction, so a SIGKILL leaves either the old state or the new one.
// Thread-safety: every method of both stores may be called from any thread.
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
  // The grid's shape, from which create() lays out the job's work units (0: none laid out).
  int64_t cells = 0, per_cell = 0;
  // The replica that alone may run it ("": any): a remote policy's credentials live only in
  // the memory of the replica that took the request.
  std::string pinned;
};

// One finished episode. n = cell * episodes_per_cell + episode, unique within a job.
struct EpisodeRecord {
  int64_t n = 0;
  eval::EvalEpisode episode{};
  double seconds = 0;  // wall time of the episode
  bool video = false;
  std::string replica;  // the server process that ran it ("" before schema 3)
};

// A job's work as claimed by one replica: episodes first .. first + count - 1 of one cell
// (n = cell * per_cell + episode). Units are laid out when the job is created, kUnitEpisodes
// episodes each (the last of a cell may be shorter).
struct WorkUnit {
  std::string job;
  int64_t unit = 0, cell = 0, first = 0, count = 0;
};
constexpr int64_t kUnitEpisodes = 4;
// A job's units in claim order: cell by cell, kUnitEpisodes episodes each.
std::vector<WorkUnit> lay_out_units(const std::string& job, int64_t cells, int64_t per_cell);

// The interface the job runner and the HTTP routes use. Work is shared out through leases:
// claim() hands a replica (one server process, named by a unique string) the oldest active
// job's next free unit for lease_s seconds; the replica renews its leases while it runs them
// and frees each unit when done. A replica that dies stops renewing, and once its leases
// expire any replica claims those units again; the (job, n) key keeps an episode from being
// stored twice, so a job's progress is the union of every replica's work.
class JobStore {
 public:
  virtual ~JobStore() = default;
  // Adds a new job (its id must be new; std::runtime_error otherwise) and its work units.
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
  // The n of the job's stored episodes with lo <= n < hi, ascending.
  virtual std::vector<int64_t> stored(const std::string& id, int64_t lo, int64_t hi) = 0;
  // Notes that episode n of the job has a video. Returns false if no such episode.
  virtual bool mark_video(const std::string& id, int64_t n) = 0;

  // Claims for `replica` the next unit nobody holds (or whose lease expired) of the oldest
  // queued or running job not pinned to another replica; a queued job becomes running, its
  // start stamped. nullopt when there is no such unit.
  virtual std::optional<WorkUnit> claim(const std::string& replica, double lease_s) = 0;
  // Extends every lease `replica` holds by lease_s from now and notes the replica alive.
  // Returns the jobs of its leases that are no longer queued or running (cancelled or failed,
  // by any replica), whose units it should stop.
  virtual std::vector<std::string> renew(const std::string& replica, double lease_s) = 0;
  // Frees a unit `replica` holds. finished: its episodes are all stored, so it is done, and
  // the job becomes done if it was its last. Otherwise (a shutdown, a cancelled job) it is
  // free for any replica, and a running job that no replica holds a lease of is queued
  // again. Returns false, changing nothing, when `replica` no longer held it.
  virtual bool free_unit(const WorkUnit& u, const std::string& replica, bool finished) = 0;
  // Frees every unit `replica` holds ("" : every replica's), as free_unit(.., false).
  virtual void release_all(const std::string& replica) = 0;
  // Lays out a job's units if it has none (a job stored by schema 2). Idempotent.
  virtual void add_units(const std::string& id, int64_t cells, int64_t per_cell) = 0;
  // Queued or running jobs with a unit that no live lease holds.
  virtual size_t waiting() = 0;
  // Fails the queued or running jobs pinned to a replica other than `replica` that has not
  // renewed for stale_s seconds (stale_s <= 0: every other replica), with `error`. Returns
  // how many.
  virtual size_t fail_orphans(const std::string& replica, double stale_s, const std::string& error) = 0;
  // Leases held now and not expired (tests check that none is left).
  virtual size_t leases_held() = 0;
  // Episodes per second of the job over its last 20 stored episodes (every replica's); 0 with
  // fewer than 2.
  virtual double recent_rate(const std::string& id) = 0;
  // Whether other processes share this store (then the runner polls it for work).
  virtual bool shared() const = 0;
  // The store in words, without a password ("sqlite:/d/jobs.sqlite", "postgresql://u@h/db").
  virtual std::string describe() const = 0;
};

// Opens (creating if needed) the SQLite database at `path`, or an in-memory one for "" or
// ":memory:". WAL journal, busy timeout, schema version checked. Throws std::runtime_error
// naming the file on failure or on a database written by a newer schema.
std::unique_ptr<JobStore> open_sqlite_store(const std::string& path);

// Connects to the PostgreSQL database of a libpq connection string
// ("postgresql://user:password@host:port/db" or "host=... dbname=..."), creating or migrating
// the schema (versioned in sieve_schema). Throws std::runtime_error, with the password
// removed from anything it says, when the server cannot be reached or the schema is newer.
std::unique_ptr<JobStore> open_postgres_store(const std::string& conninfo);

// A connection string with its password replaced by "***" (URI or key=value form).
std::string redact_conninfo(const std::string& conninfo);

// Where a server's evaluation jobs live: the store and the folder for episode videos.
struct JobStorage {
  std::shared_ptr<JobStore> store;
  std::string video_dir;       // "" if no folder could be made (jobs then record no videos)
  bool video_dir_temporary = false;  // made for this process; its owner removes it on exit
};

// The job storage of a server. job_store: a postgresql:// (or postgres://) connection string
// for a database shared by several replicas, or "" for SQLite. With a data dir, D/videos
// holds the videos (and D/jobs.sqlite the SQLite database; the folder is created); without
// one, a fresh folder under $TMPDIR (or /tmp) holds them and SQLite runs in memory.
// Throws std::runtime_error if the data dir or the database cannot be opened.
JobStorage open_job_storage(const std::string& data_dir, const std::string& job_store = "");

// ISO-8601 UTC of now, e.g. "2026-12-13T17:05:55Z".
std::string iso_now();

// The schema version this build writes (SQLite's user_version; PostgreSQL's sieve_schema).
// 3 added work units, leases, replicas, pinned jobs, episodes.stored_at and episodes.replica.
constexpr int kJobStoreSchemaVersion = 3;

}  // namespace sieve::server
