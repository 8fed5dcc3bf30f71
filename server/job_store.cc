// The SQLite job store; see job_store.h. One connection, serialised by a mutex; every
// change runs inside BEGIN IMMEDIATE .. COMMIT (rolled back on any error). One server owns
// the file, so its leases only matter within the process (the runner frees them all when it
// starts).
#include "server/job_store.h"

#include <sqlite3.h>

#include <ctime>
#include <mutex>
#include <stdexcept>

#include "common/files.h"
#include "server/job_columns.h"

namespace sieve::server {
namespace {

// Schema 3 (user_version holds kJobStoreSchemaVersion). Schema 1 lacked episodes.policy_error,
// schema 2 the work units, replicas, jobs.pinned and episodes.stored_at; kMigrations[v] takes
// a database of schema v (0: new) to the next one.
constexpr const char* kSchema2 = R"sql(
CREATE TABLE IF NOT EXISTS jobs (
  seq       INTEGER PRIMARY KEY AUTOINCREMENT,
  id        TEXT NOT NULL UNIQUE,
  name      TEXT NOT NULL,
  status    TEXT NOT NULL,
  created   TEXT NOT NULL,
  started   TEXT NOT NULL DEFAULT '',
  finished  TEXT NOT NULL DEFAULT '',
  error     TEXT NOT NULL DEFAULT '',
  grid      TEXT NOT NULL,
  total     INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS episodes (
  job       TEXT NOT NULL REFERENCES jobs(id),
  n         INTEGER NOT NULL,
  cell      INTEGER NOT NULL,
  episode   INTEGER NOT NULL,
  success   INTEGER NOT NULL,
  length    INTEGER NOT NULL,
  ret_eff   REAL NOT NULL,
  ret_safe  REAL NOT NULL,
  mean_kept REAL NOT NULL,
  seconds   REAL NOT NULL,
  video     INTEGER NOT NULL DEFAULT 0,
  policy_error TEXT,
  PRIMARY KEY (job, n),
  UNIQUE (job, cell, episode)
);
)sql";

constexpr const char* kSchema3 = R"sql(
ALTER TABLE jobs ADD COLUMN pinned TEXT NOT NULL DEFAULT '';
ALTER TABLE episodes ADD COLUMN stored_at REAL NOT NULL DEFAULT 0;
ALTER TABLE episodes ADD COLUMN replica TEXT NOT NULL DEFAULT '';
CREATE TABLE units (
  job         TEXT NOT NULL REFERENCES jobs(id),
  unit        INTEGER NOT NULL,
  cell        INTEGER NOT NULL,
  first       INTEGER NOT NULL,
  count       INTEGER NOT NULL,
  owner       TEXT,
  lease_until REAL,
  done        INTEGER NOT NULL DEFAULT 0,
  PRIMARY KEY (job, unit)
);
CREATE TABLE replicas (
  id   TEXT PRIMARY KEY,
  seen REAL NOT NULL
);
)sql";

constexpr const char* kMigrations[] = {
    kSchema2,                                                // 0 -> 2 (a new database)
    "ALTER TABLE episodes ADD COLUMN policy_error TEXT;",    // 1 -> 2
    kSchema3,                                                // 2 -> 3
};
constexpr int kMigrationTarget[] = {2, 2, 3};

// Seconds since the epoch, as SQL (SQLite's clock, millisecond resolution).
#define SQL_NOW "((julianday('now') - 2440587.5) * 86400.0)"

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw std::runtime_error(std::string("job store: ") + sqlite3_errmsg(db));
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  Stmt& bind(int i, const std::string& v) {
    check(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& bind(int i, int64_t v) {
    check(sqlite3_bind_int64(s_, i, v));
    return *this;
  }
  Stmt& bind(int i, double v) {
    check(sqlite3_bind_double(s_, i, v));
    return *this;
  }
  // true while a row is available.
  bool step() {
    int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw std::runtime_error(std::string("job store: ") + sqlite3_errmsg(db_));
  }
  std::string text(int c) const {
    auto* p = reinterpret_cast<const char*>(sqlite3_column_text(s_, c));
    return p ? std::string(p, static_cast<size_t>(sqlite3_column_bytes(s_, c))) : std::string();
  }
  int64_t integer(int c) const { return sqlite3_column_int64(s_, c); }
  double real(int c) const { return sqlite3_column_double(s_, c); }
  bool null(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }

 private:
  void check(int rc) {
    if (rc != SQLITE_OK) throw std::runtime_error(std::string("job store: ") + sqlite3_errmsg(db_));
  }
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
};

class SqliteJobStore : public JobStore {
 public:
  explicit SqliteJobStore(const std::string& path) : path_(path.empty() ? ":memory:" : path) {
    int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX;
    if (sqlite3_open_v2(path_.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
      std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
      sqlite3_close(db_);
      throw std::runtime_error(path_ + ": cannot open the job database: " + msg);
    }
    try {
      sqlite3_busy_timeout(db_, 5000);
      exec("PRAGMA journal_mode=WAL");  // in-memory databases stay in "memory" mode
      exec("PRAGMA synchronous=FULL");
      exec("PRAGMA foreign_keys=ON");
      int version = 0;
      {
        Stmt s(db_, "PRAGMA user_version");
        if (s.step()) version = static_cast<int>(s.integer(0));
      }
      if (version > kJobStoreSchemaVersion)
        throw std::runtime_error("written by a newer Sieve (schema " + std::to_string(version) + ", this build reads " +
                                 std::to_string(kJobStoreSchemaVersion) + ")");
      while (version < kJobStoreSchemaVersion) {
        exec("BEGIN IMMEDIATE");
        try {
          exec(kMigrations[version]);
          version = kMigrationTarget[version];
          exec("PRAGMA user_version=" + std::to_string(version));
          exec("COMMIT");
        } catch (...) {
          exec_noexcept("ROLLBACK");
          throw;
        }
      }
    } catch (const std::exception& e) {
      sqlite3_close(db_);
      db_ = nullptr;
      throw std::runtime_error(path_ + ": " + e.what());
    }
  }
  ~SqliteJobStore() override { sqlite3_close(db_); }

  void create(const JobRecord& j) override {
    transaction([&] {
      static const std::string insert = job_columns::insert_sql([](int) { return "?"; });
      Stmt s(db_, insert.c_str());
      int c = 0;
      job_columns::for_each(j, [&](const char*, const auto& v) { s.bind(++c, v); });
      s.step();
      insert_units(j.id, j.cells, j.per_cell);
    });
  }

  std::vector<JobRecord> list() override {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<JobRecord> out;
    Stmt s(db_, (job_columns::select_sql() + " ORDER BY j.seq DESC").c_str());
    while (s.step()) out.push_back(row(s));
    return out;
  }

  std::optional<JobRecord> get(const std::string& id) override {
    std::lock_guard<std::mutex> lk(mu_);
    Stmt s(db_, (job_columns::select_sql() + " WHERE j.id = ?").c_str());
    s.bind(1, id);
    if (!s.step()) return std::nullopt;
    return row(s);
  }

  bool set_status(const std::string& id, const std::string& status, const std::string& started,
                  const std::string& finished, const std::string& error) override {
    bool found = false;
    transaction([&] {
      Stmt s(db_, "UPDATE jobs SET status = ?, "
                  "started = CASE WHEN ? = '' THEN started ELSE ? END, "
                  "finished = CASE WHEN ? = '' THEN finished ELSE ? END, "
                  "error = CASE WHEN ? = '' THEN error ELSE ? END WHERE id = ?");
      s.bind(1, status).bind(2, started).bind(3, started).bind(4, finished).bind(5, finished);
      s.bind(6, error).bind(7, error).bind(8, id);
      s.step();
      found = sqlite3_changes(db_) > 0;
    });
    return found;
  }

  bool append_episode(const std::string& id, const EpisodeRecord& r) override {
    bool added = false;
    transaction([&] {
      Stmt s(db_, "INSERT OR IGNORE INTO episodes (job, n, cell, episode, success, length, ret_eff, ret_safe, "
                  "mean_kept, seconds, video, policy_error, replica, stored_at) "
                  "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, " SQL_NOW ")");
      const auto& e = r.episode;
      s.bind(1, id).bind(2, r.n).bind(3, static_cast<int64_t>(e.cell)).bind(4, static_cast<int64_t>(e.episode));
      s.bind(5, static_cast<int64_t>(e.success)).bind(6, static_cast<int64_t>(e.length));
      s.bind(7, e.returns[0]).bind(8, e.returns[1]).bind(9, e.mean_kept).bind(10, r.seconds);
      s.bind(11, static_cast<int64_t>(r.video));
      if (e.policy_error) s.bind(12, e.error.empty() ? std::string("policy error") : e.error);
      s.bind(13, r.replica);
      s.step();
      added = sqlite3_changes(db_) > 0;
    });
    return added;
  }

  std::vector<EpisodeRecord> episodes(const std::string& id) override {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<EpisodeRecord> out;
    Stmt s(db_, "SELECT n, cell, episode, success, length, ret_eff, ret_safe, mean_kept, seconds, video, "
                "policy_error, replica FROM episodes WHERE job = ? ORDER BY n");
    s.bind(1, id);
    while (s.step()) {
      EpisodeRecord r;
      r.n = s.integer(0);
      r.episode.cell = static_cast<size_t>(s.integer(1));
      r.episode.episode = static_cast<int>(s.integer(2));
      r.episode.success = s.integer(3) != 0;
      r.episode.length = static_cast<int>(s.integer(4));
      r.episode.returns = {s.real(5), s.real(6)};
      r.episode.mean_kept = s.real(7);
      r.seconds = s.real(8);
      r.video = s.integer(9) != 0;
      if (!s.null(10)) {
        r.episode.policy_error = true;
        r.episode.error = s.text(10);
      }
      r.replica = s.text(11);
      out.push_back(r);
    }
    return out;
  }

  std::vector<int64_t> stored(const std::string& id, int64_t lo, int64_t hi) override {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<int64_t> out;
    Stmt s(db_, "SELECT n FROM episodes WHERE job = ? AND n >= ? AND n < ? ORDER BY n");
    s.bind(1, id).bind(2, lo).bind(3, hi);
    while (s.step()) out.push_back(s.integer(0));
    return out;
  }

  bool mark_video(const std::string& id, int64_t n) override {
    bool found = false;
    transaction([&] {
      Stmt s(db_, "UPDATE episodes SET video = 1 WHERE job = ? AND n = ?");
      s.bind(1, id).bind(2, n);
      s.step();
      found = sqlite3_changes(db_) > 0;
    });
    return found;
  }

  std::optional<WorkUnit> claim(const std::string& replica, double lease_s) override {
    std::optional<WorkUnit> out;
    transaction([&] {
      {
        Stmt s(db_, "SELECT u.job, u.unit, u.cell, u.first, u.count FROM units u JOIN jobs j ON j.id = u.job "
                    "WHERE u.done = 0 AND j.status IN ('queued', 'running') AND (j.pinned = '' OR j.pinned = ?) "
                    "AND (u.owner IS NULL OR u.lease_until < " SQL_NOW ") ORDER BY j.seq, u.unit LIMIT 1");
        s.bind(1, replica);
        if (!s.step()) return;
        out = WorkUnit{s.text(0), s.integer(1), s.integer(2), s.integer(3), s.integer(4)};
      }
      Stmt u(db_, "UPDATE units SET owner = ?, lease_until = " SQL_NOW " + ? WHERE job = ? AND unit = ?");
      u.bind(1, replica).bind(2, lease_s).bind(3, out->job).bind(4, out->unit);
      u.step();
      Stmt j(db_, "UPDATE jobs SET status = 'running', started = CASE WHEN started = '' THEN ? ELSE started END "
                  "WHERE id = ? AND status IN ('queued', 'running')");
      j.bind(1, iso_now()).bind(2, out->job);
      j.step();
    });
    return out;
  }

  std::vector<std::string> renew(const std::string& replica, double lease_s) override {
    std::vector<std::string> gone;
    transaction([&] {
      Stmt r(db_, "INSERT INTO replicas (id, seen) VALUES (?, " SQL_NOW ") "
                  "ON CONFLICT (id) DO UPDATE SET seen = excluded.seen");
      r.bind(1, replica);
      r.step();
      Stmt u(db_, "UPDATE units SET lease_until = " SQL_NOW " + ? WHERE owner = ? AND done = 0");
      u.bind(1, lease_s).bind(2, replica);
      u.step();
      Stmt g(db_, "SELECT DISTINCT u.job FROM units u JOIN jobs j ON j.id = u.job "
                  "WHERE u.owner = ? AND u.done = 0 AND j.status NOT IN ('queued', 'running')");
      g.bind(1, replica);
      while (g.step()) gone.push_back(g.text(0));
    });
    return gone;
  }

  bool free_unit(const WorkUnit& w, const std::string& replica, bool finished) override {
    bool held = false;
    transaction([&] {
      Stmt u(db_, "UPDATE units SET owner = NULL, lease_until = NULL, done = ? WHERE job = ? AND unit = ? "
                  "AND owner = ? AND done = 0");
      u.bind(1, static_cast<int64_t>(finished)).bind(2, w.job).bind(3, w.unit).bind(4, replica);
      u.step();
      held = sqlite3_changes(db_) > 0;
      if (!held) return;
      if (finished) {
        Stmt j(db_, "UPDATE jobs SET status = 'done', finished = ? WHERE id = ? AND status IN ('queued', 'running') "
                    "AND NOT EXISTS (SELECT 1 FROM units WHERE job = ? AND done = 0)");
        j.bind(1, iso_now()).bind(2, w.job).bind(3, w.job);
        j.step();
      } else {
        requeue(w.job);
      }
    });
    return held;
  }

  void release_all(const std::string& replica) override {
    transaction([&] {
      std::vector<std::string> jobs;
      {
        Stmt s(db_, "SELECT DISTINCT job FROM units WHERE owner IS NOT NULL AND (? = '' OR owner = ?)");
        s.bind(1, replica).bind(2, replica);
        while (s.step()) jobs.push_back(s.text(0));
      }
      Stmt u(db_, "UPDATE units SET owner = NULL, lease_until = NULL WHERE owner IS NOT NULL AND (? = '' OR owner = ?)");
      u.bind(1, replica).bind(2, replica);
      u.step();
      for (const auto& j : jobs) requeue(j);
    });
  }

  void add_units(const std::string& id, int64_t cells, int64_t per_cell) override {
    transaction([&] {
      Stmt s(db_, "SELECT COUNT(*) FROM units WHERE job = ?");
      s.bind(1, id);
      if (s.step() && s.integer(0) > 0) return;
      insert_units(id, cells, per_cell);
    });
  }

  size_t waiting() override {
    std::lock_guard<std::mutex> lk(mu_);
    Stmt s(db_, "SELECT COUNT(*) FROM jobs j WHERE j.status IN ('queued', 'running') AND EXISTS (SELECT 1 FROM units u "
                "WHERE u.job = j.id AND u.done = 0 AND (u.owner IS NULL OR u.lease_until < " SQL_NOW "))");
    return s.step() ? static_cast<size_t>(s.integer(0)) : 0;
  }

  size_t fail_orphans(const std::string& replica, double stale_s, const std::string& error) override {
    size_t n = 0;
    transaction([&] {
      Stmt s(db_, "UPDATE jobs SET status = 'failed', error = ?, finished = ? WHERE status IN ('queued', 'running') "
                  "AND pinned <> '' AND pinned <> ? AND (? <= 0 OR NOT EXISTS (SELECT 1 FROM replicas r "
                  "WHERE r.id = jobs.pinned AND r.seen > " SQL_NOW " - ?))");
      s.bind(1, error).bind(2, iso_now()).bind(3, replica).bind(4, stale_s).bind(5, stale_s);
      s.step();
      n = static_cast<size_t>(sqlite3_changes(db_));
    });
    return n;
  }

  size_t leases_held() override {
    std::lock_guard<std::mutex> lk(mu_);
    Stmt s(db_, "SELECT COUNT(*) FROM units WHERE owner IS NOT NULL AND lease_until >= " SQL_NOW);
    return s.step() ? static_cast<size_t>(s.integer(0)) : 0;
  }

  double recent_rate(const std::string& id) override {
    std::lock_guard<std::mutex> lk(mu_);
    Stmt s(db_, "SELECT COUNT(*), MIN(stored_at), MAX(stored_at) FROM (SELECT stored_at FROM episodes "
                "WHERE job = ? AND stored_at > 0 ORDER BY stored_at DESC LIMIT 20)");
    s.bind(1, id);
    if (!s.step() || s.integer(0) < 2) return 0;
    const double span = s.real(2) - s.real(1);
    return span > 0 ? static_cast<double>(s.integer(0) - 1) / span : 0;
  }

  bool shared() const override { return false; }
  std::string describe() const override { return "sqlite:" + path_; }

 private:
  static JobRecord row(const Stmt& s) {
    return job_columns::read_row([&](int c) { return s.text(c); }, [&](int c) { return s.integer(c); });
  }

  // Inside a transaction.
  void insert_units(const std::string& id, int64_t cells, int64_t per_cell) {
    for (const auto& u : lay_out_units(id, cells, per_cell)) {
      Stmt s(db_, "INSERT OR IGNORE INTO units (job, unit, cell, first, count) VALUES (?, ?, ?, ?, ?)");
      s.bind(1, id).bind(2, u.unit).bind(3, u.cell).bind(4, u.first).bind(5, u.count);
      s.step();
    }
  }
  // Inside a transaction: a running job that nobody holds a lease of is queued again.
  void requeue(const std::string& job) {
    Stmt s(db_, "UPDATE jobs SET status = 'queued' WHERE id = ? AND status = 'running' AND NOT EXISTS "
                "(SELECT 1 FROM units WHERE job = ? AND owner IS NOT NULL AND lease_until >= " SQL_NOW ")");
    s.bind(1, job).bind(2, job);
    s.step();
  }

  void exec(const std::string& sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
      std::string msg = err ? err : sqlite3_errmsg(db_);
      sqlite3_free(err);
      throw std::runtime_error("job store: " + msg);
    }
  }
  void exec_noexcept(const char* sql) noexcept { sqlite3_exec(db_, sql, nullptr, nullptr, nullptr); }

  template <class F>
  void transaction(F&& body) {
    std::lock_guard<std::mutex> lk(mu_);
    exec("BEGIN IMMEDIATE");
    try {
      body();
      exec("COMMIT");
    } catch (...) {
      exec_noexcept("ROLLBACK");
      throw;
    }
  }

  std::string path_;
  sqlite3* db_ = nullptr;
  std::mutex mu_;
};

bool is_postgres_url(const std::string& s) {
  return s.rfind("postgresql://", 0) == 0 || s.rfind("postgres://", 0) == 0;
}

}  // namespace

std::string iso_now() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::vector<WorkUnit> lay_out_units(const std::string& job, int64_t cells, int64_t per_cell) {
  std::vector<WorkUnit> out;
  for (int64_t c = 0; c < cells; ++c)
    for (int64_t first = 0; first < per_cell; first += kUnitEpisodes)
      out.push_back({job, static_cast<int64_t>(out.size()), c, first, std::min(kUnitEpisodes, per_cell - first)});
  return out;
}

std::unique_ptr<JobStore> open_sqlite_store(const std::string& path) {
  return std::make_unique<SqliteJobStore>(path);
}

JobStorage open_job_storage(const std::string& data_dir, const std::string& job_store) {
  JobStorage js;
  if (!job_store.empty() && !is_postgres_url(job_store))
    throw std::runtime_error("--job-store must be a postgresql:// connection string (SQLite is the default: omit it), "
                             "got '" + redact_conninfo(job_store) + "'");
  if (!data_dir.empty()) {
    make_dirs(data_dir);
    js.store = job_store.empty() ? open_sqlite_store(data_dir + "/jobs.sqlite") : open_postgres_store(job_store);
    js.video_dir = data_dir + "/videos";
    return js;
  }
  js.store = job_store.empty() ? open_sqlite_store("") : open_postgres_store(job_store);
  js.video_dir = make_temp_dir("sieve-videos-");
  js.video_dir_temporary = !js.video_dir.empty();
  return js;
}

}  // namespace sieve::server
