// The SQLite job store; see job_store.h. One connection, serialised by a mutex; every
// change runs inside BEGIN IMMEDIATE .. COMMIT (rolled back on any error).
#include "server/job_store.h"

#include <sqlite3.h>

#include <mutex>
#include <stdexcept>

#include "common/files.h"

namespace sieve::server {
namespace {

// Schema 2 (user_version holds kJobStoreSchemaVersion). Schema 1 lacked episodes.policy_error;
// kMigrations[v] takes a database of schema v (0: new) to the current one.
constexpr const char* kSchema = R"sql(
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

constexpr const char* kMigrations[] = {
    kSchema,                                                 // 0 -> 2 (a new database)
    "ALTER TABLE episodes ADD COLUMN policy_error TEXT;",    // 1 -> 2
};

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
      if (version < kJobStoreSchemaVersion) {
        exec("BEGIN IMMEDIATE");
        try {
          exec(kMigrations[version]);
          exec("PRAGMA user_version=" + std::to_string(kJobStoreSchemaVersion));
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
      Stmt s(db_, "INSERT INTO jobs (id, name, status, created, started, finished, error, grid, total) "
                  "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s.bind(1, j.id).bind(2, j.name).bind(3, j.status).bind(4, j.created).bind(5, j.started);
      s.bind(6, j.finished).bind(7, j.error).bind(8, j.grid_json).bind(9, j.total);
      s.step();
    });
  }

  std::vector<JobRecord> list() override {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<JobRecord> out;
    Stmt s(db_, (std::string(kSelectJob) + " ORDER BY j.seq DESC").c_str());
    while (s.step()) out.push_back(row(s));
    return out;
  }

  std::optional<JobRecord> get(const std::string& id) override {
    std::lock_guard<std::mutex> lk(mu_);
    Stmt s(db_, (std::string(kSelectJob) + " WHERE j.id = ?").c_str());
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
                  "mean_kept, seconds, video, policy_error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      const auto& e = r.episode;
      s.bind(1, id).bind(2, r.n).bind(3, static_cast<int64_t>(e.cell)).bind(4, static_cast<int64_t>(e.episode));
      s.bind(5, static_cast<int64_t>(e.success)).bind(6, static_cast<int64_t>(e.length));
      s.bind(7, e.returns[0]).bind(8, e.returns[1]).bind(9, e.mean_kept).bind(10, r.seconds);
      s.bind(11, static_cast<int64_t>(r.video));
      if (e.policy_error) s.bind(12, e.error.empty() ? std::string("policy error") : e.error);
      s.step();
      added = sqlite3_changes(db_) > 0;
    });
    return added;
  }

  std::vector<EpisodeRecord> episodes(const std::string& id) override {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<EpisodeRecord> out;
    Stmt s(db_, "SELECT n, cell, episode, success, length, ret_eff, ret_safe, mean_kept, seconds, video, "
                "policy_error FROM episodes WHERE job = ? ORDER BY n");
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
      out.push_back(r);
    }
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

 private:
  static constexpr const char* kSelectJob =
      "SELECT j.id, j.name, j.status, j.created, j.started, j.finished, j.error, j.grid, j.total, "
      "(SELECT COUNT(*) FROM episodes e WHERE e.job = j.id) FROM jobs j";

  static JobRecord row(const Stmt& s) {
    JobRecord j;
    j.id = s.text(0);
    j.name = s.text(1);
    j.status = s.text(2);
    j.created = s.text(3);
    j.started = s.text(4);
    j.finished = s.text(5);
    j.error = s.text(6);
    j.grid_json = s.text(7);
    j.total = s.integer(8);
    j.done = s.integer(9);
    return j;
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

}  // namespace

std::unique_ptr<JobStore> open_sqlite_store(const std::string& path) {
  return std::make_unique<SqliteJobStore>(path);
}

JobStorage open_job_storage(const std::string& data_dir) {
  JobStorage js;
  if (!data_dir.empty()) {
    make_dirs(data_dir);
    js.store = open_sqlite_store(data_dir + "/jobs.sqlite");
    js.video_dir = data_dir + "/videos";
    return js;
  }
  js.video_dir = make_temp_dir("sieve-videos-");
  js.video_dir_temporary = !js.video_dir.empty();
  js.store = open_sqlite_store("");
  return js;
}

}  // namespace sieve::server
