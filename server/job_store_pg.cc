// The PostgreSQL job store; see job_store.h. Several server replicas share one database: each
// replica holds one connection (serialised by a mutex, reconnected once when it drops), every
// change is one transaction, and work is claimed unit by unit with
// SELECT .. FOR UPDATE SKIP LOCKED, so two replicas never take the same unit while a lease
// lives. Times that leases compare are the database server's clock, so replicas' clocks need
// not agree.
#include <libpq-fe.h>

#include <cstdio>
#include <mutex>
#include <regex>
#include <stdexcept>

#include "server/job_columns.h"
#include "server/job_store.h"

namespace sieve::server {
namespace {

// Seconds since the epoch on the database server.
#define PG_NOW "extract(epoch from clock_timestamp())::double precision"

// Schema 3, the first PostgreSQL one (SQLite's schema numbers, so that one version names one
// shape). Each migration takes schema `from` (0: an empty database) to `to`.
constexpr const char* kSchema3 = R"sql(
CREATE TABLE jobs (
  seq       BIGSERIAL PRIMARY KEY,
  id        TEXT NOT NULL UNIQUE,
  name      TEXT NOT NULL,
  status    TEXT NOT NULL,
  created   TEXT NOT NULL,
  started   TEXT NOT NULL DEFAULT '',
  finished  TEXT NOT NULL DEFAULT '',
  error     TEXT NOT NULL DEFAULT '',
  grid      TEXT NOT NULL,
  total     BIGINT NOT NULL,
  pinned    TEXT NOT NULL DEFAULT ''
);
CREATE TABLE episodes (
  job       TEXT NOT NULL REFERENCES jobs(id),
  n         BIGINT NOT NULL,
  cell      BIGINT NOT NULL,
  episode   BIGINT NOT NULL,
  success   BOOLEAN NOT NULL,
  length    INTEGER NOT NULL,
  ret_eff   DOUBLE PRECISION NOT NULL,
  ret_safe  DOUBLE PRECISION NOT NULL,
  mean_kept DOUBLE PRECISION NOT NULL,
  seconds   DOUBLE PRECISION NOT NULL,
  video     BOOLEAN NOT NULL DEFAULT FALSE,
  policy_error TEXT,
  replica   TEXT NOT NULL DEFAULT '',
  stored_at DOUBLE PRECISION NOT NULL,
  PRIMARY KEY (job, n),
  UNIQUE (job, cell, episode)
);
CREATE TABLE units (
  job         TEXT NOT NULL REFERENCES jobs(id),
  unit        BIGINT NOT NULL,
  cell        BIGINT NOT NULL,
  first       BIGINT NOT NULL,
  count       BIGINT NOT NULL,
  owner       TEXT,
  lease_until DOUBLE PRECISION,
  done        BOOLEAN NOT NULL DEFAULT FALSE,
  PRIMARY KEY (job, unit)
);
CREATE INDEX units_open ON units (job, unit) WHERE NOT done;
CREATE TABLE replicas (
  id   TEXT PRIMARY KEY,
  seen DOUBLE PRECISION NOT NULL
);
)sql";
struct Migration {
  int from, to;
  const char* sql;
};
constexpr Migration kMigrations[] = {{0, 3, kSchema3}};
constexpr int64_t kMigrationLock = 0x5e1e7e;  // pg_advisory_xact_lock key: one replica migrates at a time

std::string num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// A job column's value as a query parameter.
const std::string& param(const std::string& v) { return v; }
std::string param(int64_t v) { return std::to_string(v); }

class Result {
 public:
  explicit Result(PGresult* r) : r_(r) {}
  ~Result() { PQclear(r_); }
  Result(Result&& o) noexcept : r_(o.r_) { o.r_ = nullptr; }
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;
  PGresult* get() const { return r_; }
  int rows() const { return PQntuples(r_); }
  bool null(int row, int c) const { return PQgetisnull(r_, row, c) != 0; }
  std::string text(int row, int c) const { return std::string(PQgetvalue(r_, row, c), PQgetlength(r_, row, c)); }
  int64_t integer(int row, int c) const { return std::stoll(text(row, c)); }
  double real(int row, int c) const { return std::stod(text(row, c)); }
  bool boolean(int row, int c) const { return text(row, c) == "t"; }
  int64_t affected() const {
    const char* s = PQcmdTuples(r_);
    return s && *s ? std::stoll(s) : 0;
  }

 private:
  PGresult* r_;
};

class PgJobStore : public JobStore {
 public:
  explicit PgJobStore(const std::string& conninfo) : conninfo_(conninfo), shown_(redact_conninfo(conninfo)) {
    connect();
    std::lock_guard<std::mutex> lk(mu_);
    in_transaction([&] {
      q("SELECT pg_advisory_xact_lock(" + std::to_string(kMigrationLock) + ")");
      q("CREATE TABLE IF NOT EXISTS sieve_schema (version INTEGER NOT NULL)");
      Result v = q("SELECT version FROM sieve_schema");
      int version = v.rows() ? static_cast<int>(v.integer(0, 0)) : 0;
      if (version > kJobStoreSchemaVersion)
        throw std::runtime_error(shown_ + ": written by a newer Sieve (schema " + std::to_string(version) +
                                 ", this build reads " + std::to_string(kJobStoreSchemaVersion) + ")");
      const int from = version;
      for (const auto& m : kMigrations)
        if (m.from == version) {
          q(m.sql);
          version = m.to;
        }
      if (version != kJobStoreSchemaVersion)
        throw std::runtime_error(shown_ + ": no migration from schema " + std::to_string(version));
      if (from == 0) q("INSERT INTO sieve_schema (version) VALUES (" + std::to_string(version) + ")");
      else if (from != version) q("UPDATE sieve_schema SET version = " + std::to_string(version));
    });
  }
  ~PgJobStore() override { PQfinish(conn_); }

  void create(const JobRecord& j) override {
    transaction([&] {
      std::vector<std::string> values;
      job_columns::for_each(j, [&](const char*, const auto& v) { values.push_back(param(v)); });
      static const std::string insert = job_columns::insert_sql([](int i) { return "$" + std::to_string(i); });
      q(insert, values);
      insert_units(j.id, j.cells, j.per_cell);
    });
  }

  std::vector<JobRecord> list() override {
    std::vector<JobRecord> out;
    read([&] {
      Result r = q(job_columns::select_sql() + " ORDER BY j.seq DESC");
      for (int i = 0; i < r.rows(); ++i) out.push_back(row(r, i));
    });
    return out;
  }

  std::optional<JobRecord> get(const std::string& id) override {
    std::optional<JobRecord> out;
    read([&] {
      Result r = q(job_columns::select_sql() + " WHERE j.id = $1", {id});
      if (r.rows()) out = row(r, 0);
    });
    return out;
  }

  bool set_status(const std::string& id, const std::string& status, const std::string& started,
                  const std::string& finished, const std::string& error) override {
    bool found = false;
    transaction([&] {
      Result r = q("UPDATE jobs SET status = $1, started = CASE WHEN $2 = '' THEN started ELSE $2 END, "
                   "finished = CASE WHEN $3 = '' THEN finished ELSE $3 END, "
                   "error = CASE WHEN $4 = '' THEN error ELSE $4 END WHERE id = $5",
                   {status, started, finished, error, id});
      found = r.affected() > 0;
    });
    return found;
  }

  bool append_episode(const std::string& id, const EpisodeRecord& rec) override {
    bool added = false;
    const auto& e = rec.episode;
    transaction([&] {
      std::vector<std::optional<std::string>> p = {id,
                                                   std::to_string(rec.n),
                                                   std::to_string(e.cell),
                                                   std::to_string(e.episode),
                                                   e.success ? "t" : "f",
                                                   std::to_string(e.length),
                                                   num(e.returns[0]),
                                                   num(e.returns[1]),
                                                   num(e.mean_kept),
                                                   num(rec.seconds),
                                                   rec.video ? "t" : "f",
                                                   std::nullopt,
                                                   rec.replica};
      if (e.policy_error) p[11] = e.error.empty() ? std::string("policy error") : e.error;
      Result r = q_opt("INSERT INTO episodes (job, n, cell, episode, success, length, ret_eff, ret_safe, mean_kept, "
                       "seconds, video, policy_error, replica, stored_at) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, "
                       "$10, $11, $12, $13, " PG_NOW ") ON CONFLICT DO NOTHING",
                       p);
      added = r.affected() > 0;
    });
    return added;
  }

  std::vector<EpisodeRecord> episodes(const std::string& id) override {
    std::vector<EpisodeRecord> out;
    read([&] {
      Result r = q("SELECT n, cell, episode, success, length, ret_eff, ret_safe, mean_kept, seconds, video, "
                   "policy_error, replica FROM episodes WHERE job = $1 ORDER BY n",
                   {id});
      for (int i = 0; i < r.rows(); ++i) {
        EpisodeRecord e;
        e.n = r.integer(i, 0);
        e.episode.cell = static_cast<size_t>(r.integer(i, 1));
        e.episode.episode = static_cast<int>(r.integer(i, 2));
        e.episode.success = r.boolean(i, 3);
        e.episode.length = static_cast<int>(r.integer(i, 4));
        e.episode.returns = {r.real(i, 5), r.real(i, 6)};
        e.episode.mean_kept = r.real(i, 7);
        e.seconds = r.real(i, 8);
        e.video = r.boolean(i, 9);
        if (!r.null(i, 10)) {
          e.episode.policy_error = true;
          e.episode.error = r.text(i, 10);
        }
        e.replica = r.text(i, 11);
        out.push_back(e);
      }
    });
    return out;
  }

  std::vector<int64_t> stored(const std::string& id, int64_t lo, int64_t hi) override {
    std::vector<int64_t> out;
    read([&] {
      Result r = q("SELECT n FROM episodes WHERE job = $1 AND n >= $2 AND n < $3 ORDER BY n",
                   {id, std::to_string(lo), std::to_string(hi)});
      for (int i = 0; i < r.rows(); ++i) out.push_back(r.integer(i, 0));
    });
    return out;
  }

  bool mark_video(const std::string& id, int64_t n) override {
    bool found = false;
    transaction([&] {
      found = q("UPDATE episodes SET video = TRUE WHERE job = $1 AND n = $2", {id, std::to_string(n)}).affected() > 0;
    });
    return found;
  }

  std::optional<WorkUnit> claim(const std::string& replica, double lease_s) override {
    std::optional<WorkUnit> out;
    transaction([&] {
      // The row lock on the chosen unit is held to COMMIT; SKIP LOCKED makes a replica that
      // meets a unit another one is claiming right now take the next.
      Result r = q("WITH next AS (SELECT u.job, u.unit FROM units u JOIN jobs j ON j.id = u.job "
                   "WHERE NOT u.done AND j.status IN ('queued', 'running') AND (j.pinned = '' OR j.pinned = $1) "
                   "AND (u.owner IS NULL OR u.lease_until < " PG_NOW ") ORDER BY j.seq, u.unit LIMIT 1 "
                   "FOR UPDATE OF u SKIP LOCKED) "
                   "UPDATE units u SET owner = $1, lease_until = " PG_NOW " + $2::double precision FROM next "
                   "WHERE u.job = next.job AND u.unit = next.unit RETURNING u.job, u.unit, u.cell, u.first, u.count",
                   {replica, num(lease_s)});
      if (!r.rows()) return;
      out = WorkUnit{r.text(0, 0), r.integer(0, 1), r.integer(0, 2), r.integer(0, 3), r.integer(0, 4)};
      // Locks are taken units first, then the job, in every transaction (no deadlock); a job
      // already running and stamped is not touched, so claims of one job do not queue on it.
      q("UPDATE jobs SET status = 'running', started = CASE WHEN started = '' THEN $1 ELSE started END "
        "WHERE id = $2 AND (status = 'queued' OR (status = 'running' AND started = ''))",
        {iso_now(), out->job});
    });
    return out;
  }

  std::vector<std::string> renew(const std::string& replica, double lease_s) override {
    std::vector<std::string> gone;
    transaction([&] {
      q("INSERT INTO replicas (id, seen) VALUES ($1, " PG_NOW ") ON CONFLICT (id) DO UPDATE SET seen = excluded.seen",
        {replica});
      q("UPDATE units SET lease_until = " PG_NOW " + $2::double precision WHERE owner = $1 AND NOT done",
        {replica, num(lease_s)});
      Result r = q("SELECT DISTINCT u.job FROM units u JOIN jobs j ON j.id = u.job "
                   "WHERE u.owner = $1 AND NOT u.done AND j.status NOT IN ('queued', 'running')",
                   {replica});
      for (int i = 0; i < r.rows(); ++i) gone.push_back(r.text(i, 0));
    });
    return gone;
  }

  bool free_unit(const WorkUnit& w, const std::string& replica, bool finished) override {
    bool held = false;
    transaction([&] {
      held = q("UPDATE units SET owner = NULL, lease_until = NULL, done = $1 WHERE job = $2 AND unit = $3 "
               "AND owner = $4 AND NOT done",
               {finished ? "t" : "f", w.job, std::to_string(w.unit), replica})
                 .affected() > 0;
      if (!held) return;
      // Then the job's row lock (units first, then the job, as claim() takes them): it orders
      // replicas freeing units of one job, and each statement after it reads what the ones
      // before committed, so the last of them sees every unit done and marks the job done.
      q("SELECT 1 FROM jobs WHERE id = $1 FOR UPDATE", {w.job});
      if (finished)
        q("UPDATE jobs SET status = 'done', finished = $1 WHERE id = $2 AND status IN ('queued', 'running') "
          "AND NOT EXISTS (SELECT 1 FROM units WHERE job = $2 AND NOT done)",
          {iso_now(), w.job});
      else
        requeue(w.job);
    });
    return held;
  }

  void release_all(const std::string& replica) override {
    transaction([&] {
      Result r = q("UPDATE units SET owner = NULL, lease_until = NULL WHERE owner IS NOT NULL AND ($1 = '' OR owner = $1) "
                   "RETURNING job",
                   {replica});
      for (int i = 0; i < r.rows(); ++i) requeue(r.text(i, 0));
    });
  }

  void add_units(const std::string& id, int64_t cells, int64_t per_cell) override {
    transaction([&] {
      q("SELECT 1 FROM jobs WHERE id = $1 FOR UPDATE", {id});
      if (q("SELECT 1 FROM units WHERE job = $1 LIMIT 1", {id}).rows() == 0) insert_units(id, cells, per_cell);
    });
  }

  size_t waiting() override {
    size_t n = 0;
    read([&] {
      n = static_cast<size_t>(q("SELECT COUNT(*) FROM jobs j WHERE j.status IN ('queued', 'running') AND EXISTS "
                                "(SELECT 1 FROM units u WHERE u.job = j.id AND NOT u.done AND (u.owner IS NULL OR "
                                "u.lease_until < " PG_NOW "))")
                                  .integer(0, 0));
    });
    return n;
  }

  size_t fail_orphans(const std::string& replica, double stale_s, const std::string& error) override {
    size_t n = 0;
    transaction([&] {
      n = static_cast<size_t>(
          q("UPDATE jobs SET status = 'failed', error = $1, finished = $2 WHERE status IN ('queued', 'running') "
            "AND pinned <> '' AND pinned <> $3 AND ($4::double precision <= 0 OR NOT EXISTS (SELECT 1 FROM replicas r "
            "WHERE r.id = jobs.pinned AND r.seen > " PG_NOW " - $4::double precision))",
            {error, iso_now(), replica, num(stale_s)})
              .affected());
    });
    return n;
  }

  size_t leases_held() override {
    size_t n = 0;
    read([&] {
      n = static_cast<size_t>(
          q("SELECT COUNT(*) FROM units WHERE owner IS NOT NULL AND lease_until >= " PG_NOW).integer(0, 0));
    });
    return n;
  }

  double recent_rate(const std::string& id) override {
    double rate = 0;
    read([&] {
      Result r = q("SELECT COUNT(*), MIN(stored_at), MAX(stored_at) FROM (SELECT stored_at FROM episodes "
                   "WHERE job = $1 ORDER BY stored_at DESC LIMIT 20) t",
                   {id});
      if (r.integer(0, 0) < 2) return;
      const double span = r.real(0, 2) - r.real(0, 1);
      if (span > 0) rate = static_cast<double>(r.integer(0, 0) - 1) / span;
    });
    return rate;
  }

  bool shared() const override { return true; }
  std::string describe() const override { return shown_; }

 private:
  static JobRecord row(const Result& r, int i) {
    return job_columns::read_row([&](int c) { return r.text(i, c); }, [&](int c) { return r.integer(i, c); });
  }

  void connect() {
    conn_ = PQconnectdb(conninfo_.c_str());
    if (PQstatus(conn_) != CONNECTION_OK) {
      std::string msg = PQerrorMessage(conn_);
      PQfinish(conn_);
      conn_ = nullptr;
      while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
      throw std::runtime_error(shown_ + ": cannot connect to the job database: " + msg);
    }
    // Notices ("relation already exists, skipping") are not for the server's log.
    PQsetNoticeProcessor(conn_, [](void*, const char*) {}, nullptr);
  }

  // One statement with text parameters (nullopt: SQL NULL); throws with the server's message.
  Result q_opt(const std::string& sql, const std::vector<std::optional<std::string>>& params) {
    std::vector<const char*> values;
    for (const auto& p : params) values.push_back(p ? p->c_str() : nullptr);
    // Without parameters, the simple protocol: a migration is several statements.
    Result r(values.empty() ? PQexec(conn_, sql.c_str())
                            : PQexecParams(conn_, sql.c_str(), static_cast<int>(values.size()), nullptr,
                                           values.data(), nullptr, nullptr, 0));
    const ExecStatusType st = PQresultStatus(r.get());
    if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) {
      std::string msg = PQresultErrorMessage(r.get());
      if (msg.empty()) msg = PQerrorMessage(conn_);
      while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
      throw std::runtime_error("job store: " + msg);
    }
    return r;
  }
  Result q(const std::string& sql, const std::vector<std::string>& params = {}) {
    std::vector<std::optional<std::string>> p(params.begin(), params.end());
    return q_opt(sql, p);
  }

  template <class F>
  void in_transaction(F&& body) {
    q("BEGIN");
    try {
      body();
      q("COMMIT");
    } catch (...) {
      if (PQstatus(conn_) == CONNECTION_OK) {
        PGresult* r = PQexec(conn_, "ROLLBACK");
        PQclear(r);
      }
      throw;
    }
  }

  // Runs body on the connection; when the connection has dropped (the database restarted),
  // it is made again and body retried once.
  template <class F>
  void on_connection(F&& body) {
    std::lock_guard<std::mutex> lk(mu_);
    if (PQstatus(conn_) != CONNECTION_OK) PQreset(conn_);
    try {
      body();
    } catch (const std::exception&) {
      if (PQstatus(conn_) == CONNECTION_OK) throw;
      PQreset(conn_);
      if (PQstatus(conn_) != CONNECTION_OK)
        throw std::runtime_error(shown_ + ": lost the job database: " + std::string(PQerrorMessage(conn_)));
      body();
    }
  }
  // A change: one transaction.
  template <class F>
  void transaction(F&& body) {
    on_connection([&] { in_transaction(body); });
  }
  // A read: its one statement needs no transaction around it.
  template <class F>
  void read(F&& body) {
    on_connection(body);
  }

  // Inside a transaction.
  void insert_units(const std::string& id, int64_t cells, int64_t per_cell) {
    for (const auto& u : lay_out_units(id, cells, per_cell))
      q("INSERT INTO units (job, unit, cell, first, count) VALUES ($1, $2, $3, $4, $5) ON CONFLICT DO NOTHING",
        {id, std::to_string(u.unit), std::to_string(u.cell), std::to_string(u.first), std::to_string(u.count)});
  }
  // Inside a transaction: a running job that nobody holds a lease of is queued again.
  void requeue(const std::string& job) {
    q("UPDATE jobs SET status = 'queued' WHERE id = $1 AND status = 'running' AND NOT EXISTS "
      "(SELECT 1 FROM units WHERE job = $1 AND owner IS NOT NULL AND lease_until >= " PG_NOW ")",
      {job});
  }

  std::string conninfo_, shown_;
  PGconn* conn_ = nullptr;
  std::mutex mu_;
};

}  // namespace

std::unique_ptr<JobStore> open_postgres_store(const std::string& conninfo) {
  return std::make_unique<PgJobStore>(conninfo);
}

std::string redact_conninfo(const std::string& s) {
  // URI: scheme://user:password@host... (any scheme: a mistyped one is shown in errors too),
  // and password=... in its query or in key=value form.
  static const std::regex uri_pw(R"(^([A-Za-z][A-Za-z0-9+.-]*://[^:/@?#]*):[^@/?#]*@)");
  static const std::regex kv_pw(R"((^|[\s?&])password\s*=\s*('(?:[^'\\]|\\.)*'|[^\s&]*))");
  std::string out = std::regex_replace(s, uri_pw, "$1:***@");
  return std::regex_replace(out, kv_pw, "$1password=***");
}

}  // namespace sieve::server
