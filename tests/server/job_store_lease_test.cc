// Work units and leases, the same checks on both job stores: SQLite (always) and PostgreSQL
// (when SIEVE_TEST_POSTGRES holds a connection string; tests/server/with_postgres.py starts a
// throw-away cluster and sets it). Claims in order, expiry and re-claim, renewals, cancel
// seen through renew, release and requeue, pinned jobs and orphans, and concurrent claimers
// (each with its own connection) that never share a unit and finish the job exactly once.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>

#include "server/job_store.h"

namespace sieve::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// Opens a connection to one store; every call of a test's opener reaches the same database.
using Opener = std::function<std::unique_ptr<JobStore>()>;

class Leases : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    static std::mt19937_64 rng{std::random_device{}()};
    tag_ = std::to_string(rng() % 1000000000ull);
    if (GetParam() == "postgres") {
      const char* url = std::getenv("SIEVE_TEST_POSTGRES");
      if (!url || !*url) GTEST_SKIP() << "SIEVE_TEST_POSTGRES is not set (tests/server/with_postgres.py sets it)";
      std::string u = url;
      open = [u] { return open_postgres_store(u); };
    } else {
      dir_ = (fs::temp_directory_path() / ("sieve-leases-" + tag_)).string();
      fs::create_directories(dir_);
      std::string db = dir_ + "/jobs.sqlite";
      open = [db] { return open_sqlite_store(db); };
    }
    store = open();
    // The PostgreSQL database is shared by the tests: earlier tests' jobs must not be claimed.
    for (const auto& j : store->list())
      if (j.status == "queued" || j.status == "running") store->set_status(j.id, "cancelled", "", iso_now());
  }
  void TearDown() override {
    store.reset();
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  // A new queued job of `cells` cells x `per_cell` episodes, its id unique in the database.
  std::string add_job(int64_t cells, int64_t per_cell, const std::string& pinned = "") {
    JobRecord j;
    j.id = "e-" + tag_ + "-" + std::to_string(jobs_++);
    j.name = "lease test";
    j.status = "queued";
    j.created = iso_now();
    j.grid_json = "{}";
    j.total = cells * per_cell;
    j.cells = cells;
    j.per_cell = per_cell;
    j.pinned = pinned;
    store->create(j);
    return j.id;
  }
  void store_unit(JobStore& s, const WorkUnit& u, int64_t per_cell, const std::string& replica) {
    for (int64_t e = u.first; e < u.first + u.count; ++e) {
      EpisodeRecord r;
      r.n = u.cell * per_cell + e;
      r.episode.cell = static_cast<size_t>(u.cell);
      r.episode.episode = static_cast<int>(e);
      r.replica = replica;
      s.append_episode(u.job, r);
    }
  }
  std::string r(const std::string& name) const { return name + "-" + tag_; }

  Opener open;
  std::unique_ptr<JobStore> store;

 private:
  std::string tag_, dir_;
  int jobs_ = 0;
};

TEST_P(Leases, UnitsAreClaimedInOrderAndTheLastOneFinishesTheJob) {
  const std::string id = add_job(2, 6);  // units: cell 0 [0,4) [4,6), cell 1 [0,4) [4,6)
  const std::string a = r("a"), b = r("b");
  auto u0 = store->claim(a, 30);
  ASSERT_TRUE(u0);
  EXPECT_EQ(u0->job, id);
  EXPECT_EQ(u0->unit, 0);
  EXPECT_EQ(u0->cell, 0);
  EXPECT_EQ(u0->first, 0);
  EXPECT_EQ(u0->count, 4);
  auto j = store->get(id);
  EXPECT_EQ(j->status, "running");
  EXPECT_FALSE(j->started.empty());
  auto u1 = store->claim(b, 30);
  ASSERT_TRUE(u1);
  EXPECT_EQ(u1->unit, 1);
  EXPECT_EQ(u1->first, 4);
  EXPECT_EQ(u1->count, 2);
  EXPECT_FALSE(store->free_unit(*u0, b, true)) << "b does not hold unit 0";
  store_unit(*store, *u0, 6, a);
  EXPECT_EQ(store->stored(id, 0, 4), (std::vector<int64_t>{0, 1, 2, 3}));
  EXPECT_EQ(store->stored(id, 2, 3), (std::vector<int64_t>{2}));
  EXPECT_TRUE(store->free_unit(*u0, a, true));
  EXPECT_FALSE(store->free_unit(*u0, a, true)) << "a unit is freed once";
  EXPECT_EQ(store->get(id)->status, "running");
  std::vector<WorkUnit> rest;
  while (auto u = store->claim(a, 30)) rest.push_back(*u);
  ASSERT_EQ(rest.size(), 2u);
  EXPECT_EQ(rest[0].cell, 1);
  EXPECT_EQ(rest[1].first, 4);
  for (const auto& u : rest) {
    store_unit(*store, u, 6, a);
    EXPECT_TRUE(store->free_unit(u, a, true));
  }
  EXPECT_EQ(store->get(id)->status, "running") << "b's unit is not done yet";
  store_unit(*store, *u1, 6, b);
  EXPECT_TRUE(store->free_unit(*u1, b, true));
  j = store->get(id);
  EXPECT_EQ(j->status, "done");
  EXPECT_FALSE(j->finished.empty());
  EXPECT_EQ(j->done, 12);
  EXPECT_FALSE(store->claim(a, 30));
  EXPECT_EQ(store->leases_held(), 0u);
  auto eps = store->episodes(id);
  ASSERT_EQ(eps.size(), 12u);
  EXPECT_EQ(eps[4].replica, b);
  EXPECT_EQ(eps[0].replica, a);
}

TEST_P(Leases, AnExpiredLeaseIsClaimedAgainAndARenewedOneIsNot) {
  const std::string id = add_job(1, 12);  // three units
  const std::string a = r("a"), b = r("b");
  auto ua = store->claim(a, 0.5);
  ASSERT_TRUE(ua);
  EXPECT_EQ(ua->unit, 0);
  auto ub = store->claim(b, 30);
  ASSERT_TRUE(ub);
  EXPECT_EQ(ub->unit, 1) << "a's live lease is skipped";
  std::this_thread::sleep_for(900ms);
  auto again = store->claim(b, 30);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->unit, 0) << "a stopped renewing: its unit is b's now";
  EXPECT_FALSE(store->free_unit(*ua, a, true)) << "a lost the unit";
  // A renewed lease outlives its first term (renewed at a quarter of it, as the runner does;
  // wide margins, for a loaded machine).
  auto uc = store->claim(a, 1.2);
  ASSERT_TRUE(uc);
  EXPECT_EQ(uc->unit, 2);
  for (int i = 0; i < 8; ++i) {
    std::this_thread::sleep_for(300ms);
    EXPECT_TRUE(store->renew(a, 1.2).empty());
  }
  EXPECT_FALSE(store->claim(b, 30)) << "every unit is held";
  EXPECT_TRUE(store->free_unit(*uc, a, false));
  auto freed = store->claim(b, 30);
  ASSERT_TRUE(freed);
  EXPECT_EQ(freed->unit, 2);
  store->release_all(b);
  EXPECT_EQ(store->get(id)->status, "queued") << "no replica holds a unit of it";
  EXPECT_EQ(store->leases_held(), 0u);
}

TEST_P(Leases, ACancelIsSeenThroughRenewAndItsUnitsAreNotClaimed) {
  const std::string id = add_job(1, 8);
  const std::string a = r("a");
  auto u = store->claim(a, 30);
  ASSERT_TRUE(u);
  auto other = open();  // another replica's connection cancels it
  ASSERT_TRUE(other->set_status(id, "cancelled", "", iso_now()));
  EXPECT_EQ(store->renew(a, 30), (std::vector<std::string>{id}));
  EXPECT_FALSE(store->claim(a, 30));
  EXPECT_TRUE(store->free_unit(*u, a, false));
  EXPECT_EQ(store->get(id)->status, "cancelled");
  EXPECT_TRUE(store->renew(a, 30).empty());
  EXPECT_EQ(store->waiting(), 0u);
}

TEST_P(Leases, PinnedJobsRunOnlyOnTheirReplicaAndFailWhenItIsGone) {
  const std::string a = r("a"), b = r("b");
  const std::string id = add_job(1, 2, a);
  EXPECT_FALSE(store->claim(b, 30)) << "pinned to a";
  store->renew(a, 30);  // a is alive
  EXPECT_EQ(store->fail_orphans(b, 60, "gone"), 0u);
  EXPECT_EQ(store->get(id)->status, "queued");
  std::this_thread::sleep_for(600ms);
  EXPECT_EQ(store->fail_orphans(b, 0.3, "gone"), 1u) << "a has not renewed for 0.3 s";
  auto j = store->get(id);
  EXPECT_EQ(j->status, "failed");
  EXPECT_EQ(j->error, "gone");
  const std::string id2 = add_job(1, 2, a);
  EXPECT_EQ(store->fail_orphans(a, 0, "gone"), 0u) << "a's own jobs are not orphans";
  auto u = store->claim(a, 30);
  ASSERT_TRUE(u);
  EXPECT_EQ(u->job, id2);
  store->release_all(a);
}

TEST_P(Leases, AddUnitsLaysOutAJobOnceAndTheOldestJobGoesFirst) {
  JobRecord old;
  old.id = "e-old-" + r("x");
  old.status = "queued";
  old.created = iso_now();
  old.grid_json = "{}";
  old.total = 5;
  store->create(old);  // no shape: no units, as a schema-2 job
  const std::string a = r("a");
  EXPECT_FALSE(store->claim(a, 30));
  store->add_units(old.id, 1, 5);
  store->add_units(old.id, 1, 5);
  const std::string newer = add_job(1, 1);
  std::vector<WorkUnit> got;
  while (auto u = store->claim(a, 30)) got.push_back(*u);
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[0].job, old.id);
  EXPECT_EQ(got[1].job, old.id);
  EXPECT_EQ(got[1].count, 1);
  EXPECT_EQ(got[2].job, newer);
  store->release_all(a);
}

TEST_P(Leases, ConcurrentClaimersNeverShareAUnitAndFinishTheJobOnce) {
  const int64_t cells = 10, per_cell = 8;  // 20 units
  const std::string id = add_job(cells, per_cell);
  std::mutex mu;
  std::map<int64_t, int> claimed;
  std::atomic<int> errors{0};
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([&, t] {
      try {
        auto s = open();  // its own connection, as another replica
        const std::string me = r("w" + std::to_string(t));
        while (auto u = s->claim(me, 30)) {
          {
            std::lock_guard<std::mutex> lk(mu);
            ++claimed[u->unit];
          }
          store_unit(*s, *u, per_cell, me);
          if (!s->free_unit(*u, me, true)) ++errors;
        }
      } catch (const std::exception& e) {
        ADD_FAILURE() << e.what();
        ++errors;
      }
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(errors.load(), 0);
  ASSERT_EQ(claimed.size(), 20u);
  for (const auto& [unit, times] : claimed) EXPECT_EQ(times, 1) << "unit " << unit;
  auto j = store->get(id);
  EXPECT_EQ(j->status, "done");
  EXPECT_EQ(j->done, cells * per_cell);
  EXPECT_EQ(store->leases_held(), 0u);
  EXPECT_GT(store->recent_rate(id), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Stores, Leases, ::testing::Values("sqlite", "postgres"),
                         [](const auto& info) { return info.param; });

TEST(Conninfo, PasswordsAreRedacted) {
  EXPECT_EQ(redact_conninfo("postgresql://sieve:s3cr3t@db.lab:5432/jobs"), "postgresql://sieve:***@db.lab:5432/jobs");
  EXPECT_EQ(redact_conninfo("postgres://u:p%40ss@h/db?sslmode=require"), "postgres://u:***@h/db?sslmode=require");
  EXPECT_EQ(redact_conninfo("postgresql://h/db?user=u&password=pw1&sslmode=disable"),
            "postgresql://h/db?user=u&password=***&sslmode=disable");
  EXPECT_EQ(redact_conninfo("host=h dbname=d password=pw2 user=u"), "host=h dbname=d password=*** user=u");
  EXPECT_EQ(redact_conninfo("host=h password='a b\\' c' user=u"), "host=h password=*** user=u");
  EXPECT_EQ(redact_conninfo("postgresql://u@h/db"), "postgresql://u@h/db");
}

TEST(Conninfo, UnreachableServerIsAClearError) {
  try {
    open_postgres_store("postgresql://u:hunter22@127.0.0.1:1/db?connect_timeout=2");
    FAIL() << "connected to port 1";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("cannot connect to the job database"), std::string::npos) << m;
    EXPECT_EQ(m.find("hunter22"), std::string::npos) << m;
    EXPECT_NE(m.find("postgresql://u:***@127.0.0.1:1/db"), std::string::npos) << m;
  }
}

TEST(JobStorageChoice, RejectsAStoreThatIsNotPostgres) {
  try {
    open_job_storage("", "mysql://u:pw@h/db");
    FAIL() << "accepted mysql://";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("postgresql://"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find(":pw@"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace sieve::server
