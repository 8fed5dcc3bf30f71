// The evaluation-job store (SQLite): create, list, status, idempotent episode appends,
// reopening from disk, schema version, concurrent writers.
#include "server/job_store.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>
#include <thread>

namespace sieve::server {
namespace {

namespace fs = std::filesystem;

std::string temp_dir() {
  std::string t = (fs::temp_directory_path() / "sieve-jobstore-XXXXXX").string();
  std::vector<char> buf(t.begin(), t.end());
  buf.push_back('\0');
  EXPECT_NE(::mkdtemp(buf.data()), nullptr);
  return buf.data();
}

JobRecord job(const std::string& id, int64_t total = 6) {
  JobRecord j;
  j.id = id;
  j.name = "label " + id;
  j.status = "queued";
  j.created = "2026-12-13T17:00:00Z";
  j.grid_json = R"({"tasks":["button-press"]})";
  j.total = total;
  return j;
}

EpisodeRecord episode(size_t cell, int ep, int per_cell = 3) {
  EpisodeRecord r;
  r.n = static_cast<int64_t>(cell) * per_cell + ep;
  r.episode.cell = cell;
  r.episode.episode = ep;
  r.episode.success = ep % 2 == 0;
  r.episode.length = 100 + ep;
  r.episode.returns = {-1.5 - ep, -0.25};
  r.episode.mean_kept = 64;
  r.seconds = 0.5;
  return r;
}

TEST(JobStore, CreateListGet) {
  auto s = open_sqlite_store("");
  s->create(job("e-1"));
  s->create(job("e-2"));
  auto all = s->list();
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].id, "e-2");  // newest first
  EXPECT_EQ(all[1].id, "e-1");
  auto g = s->get("e-1");
  ASSERT_TRUE(g);
  EXPECT_EQ(g->name, "label e-1");
  EXPECT_EQ(g->status, "queued");
  EXPECT_EQ(g->grid_json, R"({"tasks":["button-press"]})");
  EXPECT_EQ(g->total, 6);
  EXPECT_EQ(g->done, 0);
  EXPECT_EQ(g->started, "");
  EXPECT_FALSE(s->get("e-3"));
  EXPECT_THROW(s->create(job("e-1")), std::runtime_error);  // ids are unique
  EXPECT_EQ(s->list().size(), 2u);                          // and the failed insert left nothing
}

TEST(JobStore, StatusKeepsEarlierTimes) {
  auto s = open_sqlite_store("");
  s->create(job("e-1"));
  EXPECT_TRUE(s->set_status("e-1", "running", "2026-12-13T17:01:00Z"));
  EXPECT_TRUE(s->set_status("e-1", "failed", "", "2026-12-13T17:02:00Z", "boom"));
  auto g = s->get("e-1");
  EXPECT_EQ(g->status, "failed");
  EXPECT_EQ(g->started, "2026-12-13T17:01:00Z");
  EXPECT_EQ(g->finished, "2026-12-13T17:02:00Z");
  EXPECT_EQ(g->error, "boom");
  EXPECT_FALSE(s->set_status("nope", "done"));
}

TEST(JobStore, AppendingAnEpisodeTwiceIsIgnored) {
  auto s = open_sqlite_store("");
  s->create(job("e-1"));
  s->create(job("e-2"));
  EXPECT_TRUE(s->append_episode("e-1", episode(0, 0)));
  EXPECT_TRUE(s->append_episode("e-1", episode(1, 2)));
  EXPECT_FALSE(s->append_episode("e-1", episode(0, 0)));  // the same (cell, episode) again
  auto other_n = episode(1, 2);
  other_n.n = 99;  // a different n cannot smuggle in the same (cell, episode) either
  EXPECT_FALSE(s->append_episode("e-1", other_n));
  EXPECT_TRUE(s->append_episode("e-2", episode(0, 0)));  // another job's episodes are separate
  EXPECT_THROW(s->append_episode("unknown", episode(0, 0)), std::runtime_error);  // foreign key
  auto eps = s->episodes("e-1");
  ASSERT_EQ(eps.size(), 2u);
  EXPECT_EQ(eps[0].n, 0);
  EXPECT_EQ(eps[1].n, 5);
  EXPECT_EQ(eps[1].episode.cell, 1u);
  EXPECT_EQ(eps[1].episode.episode, 2);
  EXPECT_EQ(eps[1].episode.length, 102);
  EXPECT_DOUBLE_EQ(eps[1].episode.returns[0], -3.5);
  EXPECT_DOUBLE_EQ(eps[1].episode.returns[1], -0.25);
  EXPECT_TRUE(eps[0].episode.success);
  EXPECT_EQ(s->get("e-1")->done, 2);
  EXPECT_TRUE(s->mark_video("e-1", 5));
  EXPECT_FALSE(s->mark_video("e-1", 4));
  EXPECT_TRUE(s->episodes("e-1")[1].video);
  EXPECT_FALSE(s->episodes("e-1")[0].video);
}

TEST(JobStore, ReopensFromDiskWithEverything) {
  const std::string dir = temp_dir();
  const std::string db = dir + "/jobs.sqlite";
  {
    auto s = open_sqlite_store(db);
    s->create(job("e-1", 9));
    s->set_status("e-1", "running", "2026-12-13T17:01:00Z");
    for (int e = 0; e < 3; ++e) s->append_episode("e-1", episode(0, e));
    EXPECT_TRUE(fs::exists(db + "-wal"));  // WAL journal
  }
  auto s = open_sqlite_store(db);
  auto g = s->get("e-1");
  ASSERT_TRUE(g);
  EXPECT_EQ(g->status, "running");  // what a resumed server sees: re-queue it
  EXPECT_EQ(g->done, 3);
  EXPECT_EQ(g->total, 9);
  auto eps = s->episodes("e-1");
  ASSERT_EQ(eps.size(), 3u);
  for (int e = 0; e < 3; ++e) {
    EXPECT_EQ(eps[e].episode.episode, e);
    EXPECT_EQ(eps[e].episode.length, 100 + e);
  }
  EXPECT_FALSE(s->append_episode("e-1", episode(0, 1)));  // still not twice after a reopen
  fs::remove_all(dir);
}

TEST(JobStore, MigratesASchema1DatabaseAndKeepsPolicyErrors) {
  const std::string dir = temp_dir();
  const std::string db = dir + "/jobs.sqlite";
  {
    // A database as schema 1 wrote it: episodes without policy_error.
    sqlite3* h = nullptr;
    ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
    const char* v1 = R"sql(
      CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, name TEXT NOT NULL,
        status TEXT NOT NULL, created TEXT NOT NULL, started TEXT NOT NULL DEFAULT '', finished TEXT NOT NULL
        DEFAULT '', error TEXT NOT NULL DEFAULT '', grid TEXT NOT NULL, total INTEGER NOT NULL);
      CREATE TABLE episodes (job TEXT NOT NULL REFERENCES jobs(id), n INTEGER NOT NULL, cell INTEGER NOT NULL,
        episode INTEGER NOT NULL, success INTEGER NOT NULL, length INTEGER NOT NULL, ret_eff REAL NOT NULL,
        ret_safe REAL NOT NULL, mean_kept REAL NOT NULL, seconds REAL NOT NULL, video INTEGER NOT NULL DEFAULT 0,
        PRIMARY KEY (job, n), UNIQUE (job, cell, episode));
      INSERT INTO jobs (id, name, status, created, grid, total) VALUES ('e-old', '', 'done', 'x', '{}', 2);
      INSERT INTO episodes VALUES ('e-old', 0, 0, 0, 1, 90, -3.0, -1.0, 64.0, 0.5, 0);
      PRAGMA user_version=1;)sql";
    ASSERT_EQ(sqlite3_exec(h, v1, nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(h);
  }
  auto store = open_sqlite_store(db);
  auto old = store->episodes("e-old");
  ASSERT_EQ(old.size(), 1u);
  EXPECT_TRUE(old[0].episode.success);
  EXPECT_FALSE(old[0].episode.policy_error);
  EpisodeRecord bad = episode(0, 1, 1);
  bad.n = 1;
  bad.episode.policy_error = true;
  bad.episode.error = "no answer from http://policy:8000/act within 300 ms";
  EXPECT_TRUE(store->append_episode("e-old", bad));
  store.reset();
  auto again = open_sqlite_store(db)->episodes("e-old");
  ASSERT_EQ(again.size(), 2u);
  EXPECT_FALSE(again[0].episode.policy_error);
  EXPECT_TRUE(again[1].episode.policy_error);
  EXPECT_EQ(again[1].episode.error, bad.episode.error);
  fs::remove_all(dir);
}

TEST(JobStore, RefusesANewerSchema) {
  const std::string dir = temp_dir();
  const std::string db = dir + "/jobs.sqlite";
  { open_sqlite_store(db)->create(job("e-1")); }
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  int version = -1;
  sqlite3_exec(
      h, "PRAGMA user_version", [](void* v, int, char** vals, char**) {
        *static_cast<int*>(v) = std::atoi(vals[0]);
        return 0;
      },
      &version, nullptr);
  EXPECT_EQ(version, kJobStoreSchemaVersion);
  char mode[16] = {};
  sqlite3_exec(
      h, "PRAGMA journal_mode", [](void* m, int, char** vals, char**) {
        std::snprintf(static_cast<char*>(m), 16, "%s", vals[0]);
        return 0;
      },
      mode, nullptr);
  EXPECT_STREQ(mode, "wal");
  ASSERT_EQ(sqlite3_exec(h, "PRAGMA user_version=99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(h);
  try {
    open_sqlite_store(db);
    FAIL() << "opened a database of schema 99";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("newer"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(JobStore, UnopenableFileNamesIt) {
  try {
    open_sqlite_store("/nonexistent-dir/for/sure/jobs.sqlite");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/for/sure/jobs.sqlite"), std::string::npos);
  }
}

TEST(JobStore, ConcurrentWritersLoseNothing) {
  const std::string dir = temp_dir();
  auto s = open_sqlite_store(dir + "/jobs.sqlite");
  s->create(job("e-1", 200));
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([&, t] {
      for (int e = 0; e < 50; ++e) {
        s->append_episode("e-1", episode(static_cast<size_t>(t), e, 50));
        s->append_episode("e-1", episode(static_cast<size_t>(t), e, 50));  // duplicate, ignored
        s->list();
      }
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(s->get("e-1")->done, 200);
  EXPECT_EQ(s->episodes("e-1").size(), 200u);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace sieve::server
