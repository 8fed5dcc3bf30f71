// Evaluation jobs: request parsing (400 vs 422), the normalised grid round trip, CSV, the
// WebM writer, and the runner (queue limit, cancel, re-queue on restart, a real run).
#include "server/eval_jobs.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <thread>

#include "common/paths.h"
#include "server/api_error.h"
#include "server/video.h"
#include "sim/task.h"

namespace sieve::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

int status_of(const std::string& body) {
  try {
    parse_job_request(body);
    return 0;
  } catch (const ApiError& e) {
    EXPECT_FALSE(std::string(e.what()).empty());
    return e.status;
  }
}

eval::EvalEpisode ep(size_t cell, int episode, bool success, int length, std::array<double, 2> returns) {
  eval::EvalEpisode e;
  e.cell = cell;
  e.episode = episode;
  e.success = success;
  e.length = length;
  e.returns = returns;
  e.mean_kept = 64;
  return e;
}

TEST(JobRequest, Defaults) {
  auto s = parse_job_request(R"({"suite": "mw8"})");
  EXPECT_EQ(s.grid.tasks.size(), 8u);
  ASSERT_EQ(s.grid.perturbations.size(), 1u);
  EXPECT_TRUE(s.grid.perturbations[0].empty());
  EXPECT_EQ(s.grid.keep_ratios, std::vector<double>{0.5});
  ASSERT_EQ(s.grid.preferences.size(), 1u);
  EXPECT_EQ(s.grid.preferences[0].label, "balanced");
  EXPECT_EQ(s.grid.episodes, 5);
  EXPECT_EQ(s.videos, 0);
  EXPECT_FALSE(s.overlay);
}

TEST(JobRequest, FullGrid) {
  auto s = parse_job_request(R"({"name": "n", "tasks": ["drawer-open", "hammer"],
      "perturbations": ["none", "light:3", "light:3+layout:1"], "keep_ratios": [0.25, 1],
      "preferences": ["carefully", [1, 3], "very rapidly"], "episodes": 4, "seed": 7,
      "videos": 9, "overlay": true})");
  EXPECT_EQ(s.name, "n");
  EXPECT_EQ(s.grid.tasks, (std::vector<std::string>{"drawer-open", "hammer"}));
  ASSERT_EQ(s.grid.perturbations.size(), 3u);
  EXPECT_EQ(s.grid.perturbations[2].to_string(), "light:3+layout:1");
  EXPECT_FLOAT_EQ(s.grid.preferences[0].w[0], 0.3f);
  EXPECT_FLOAT_EQ(s.grid.preferences[1].w[0], 0.25f);
  EXPECT_EQ(s.grid.preferences[1].label, "1,3");
  EXPECT_GT(s.grid.preferences[2].w[0], 0.9f);
  EXPECT_EQ(s.grid.seed, 7u);
  EXPECT_EQ(s.videos, 4);  // at most the episodes per cell
  EXPECT_TRUE(s.overlay);
  EXPECT_EQ(s.grid.total_episodes(), 2u * 3 * 2 * 3 * 4);
}

TEST(JobRequest, MalformedIs400) {
  for (const char* b : {"{", "[]", "7", R"({"suite": "mw8", "bogus": 1})", R"({"tasks": "hammer"})",
                        R"({"tasks": ["hammer"], "suite": "mw8"})", R"({})", R"({"suite": 8})",
                        R"({"tasks": [1]})", R"({"suite": "mw8", "episodes": "5"})",
                        R"({"suite": "mw8", "episodes": 2.5})", R"({"suite": "mw8", "seed": -1})",
                        R"({"suite": "mw8", "overlay": 1})", R"({"suite": "mw8", "keep_ratios": ["0.5"]})",
                        R"({"suite": "mw8", "preferences": [7]})", R"({"suite": "mw8", "perturbations": [3]})",
                        R"({"suite": "mw8", "name": 3})", R"({"suite": "mw8", "videos": true})"})
    EXPECT_EQ(status_of(b), 400) << b;
}

TEST(JobRequest, InvalidGridIs422) {
  for (const char* b : {R"({"tasks": ["no-such-task"]})", R"({"suite": "mw9"})", R"({"tasks": []})",
                        R"({"tasks": ["hammer", "hammer"]})", R"({"suite": "mw8", "perturbations": ["fog:2"]})",
                        R"({"suite": "mw8", "perturbations": ["light:9"]})", R"({"suite": "mw8", "perturbations": []})",
                        R"({"suite": "mw8", "keep_ratios": [0]})", R"({"suite": "mw8", "keep_ratios": [1.5]})",
                        R"({"suite": "mw8", "episodes": 0})", R"({"suite": "mw8", "episodes": 201})",
                        R"({"suite": "mw8", "preferences": ["sideways"]})", R"({"suite": "mw8", "preferences": [[0, 0]]})",
                        R"({"suite": "mw8", "preferences": [[1, -1]]})", R"({"suite": "mw8", "preferences": [[1, 2, 3]]})",
                        R"({"suite": "mw8", "videos": -1})",
                        R"({"suite": "all", "episodes": 200, "keep_ratios": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]})"})
    EXPECT_EQ(status_of(b), 422) << b;
}

TEST(JobRequest, NormalisedGridRoundTrips) {
  auto s = parse_job_request(R"({"tasks": ["hammer"], "perturbations": ["light:3+camera:2", "none"],
      "keep_ratios": [0.3, 0.7], "preferences": ["rapidly", [0.2, 0.8]], "episodes": 3, "videos": 1})");
  json j = job_spec_to_json(s);
  EXPECT_EQ(j["perturbations"][0], "light:3+camera:2");
  EXPECT_EQ(j["preferences"][0]["w"][0].get<double>(), 0.9);  // rounded, not 0.8999999761
  auto back = job_spec_from_json("x", j.dump());
  auto a = eval::grid_cells(s.grid), b = eval::grid_cells(back.grid);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].task, b[i].task);
    EXPECT_EQ(a[i].perturbation, b[i].perturbation);
    EXPECT_EQ(a[i].keep_ratio, b[i].keep_ratio);
    EXPECT_EQ(a[i].preference.label, b[i].preference.label);
    EXPECT_EQ(a[i].preference.w, b[i].preference.w);  // bit-identical floats: resumed runs match
  }
  EXPECT_EQ(back.videos, 1);
  EXPECT_EQ(back.grid.seed, s.grid.seed);
}

TEST(JobResults, CsvAndJson) {
  auto s = parse_job_request(R"({"tasks": ["hammer"], "perturbations": ["light:3+camera:2"],
      "preferences": [[0.3, 0.7], "carefully"], "episodes": 2})");
  std::vector<eval::EvalEpisode> eps = {ep(0, 0, true, 50, {-2, -1}), ep(0, 1, false, 150, {-4, -3}),
                                         ep(1, 0, true, 60, {-1, -1}), ep(1, 1, false, 0, {0, 0})};
  eps.back().policy_error = true;  // no verdict: counted apart, not as a failure
  eps.back().error = "no answer within 300 ms";
  auto rep = eval::summarize(s.grid, eps);
  std::string csv = results_csv(rep);
  EXPECT_EQ(csv.substr(0, csv.find('\n')),
            "task,perturbation,keep_ratio,preference,w_efficiency,w_safety,episodes,successes,success_rate,"
            "ci95_low,ci95_high,return_efficiency,return_safety,mean_length,mean_kept_tokens,policy_errors,"
            "return_efficiency_sd,return_safety_sd");
  EXPECT_NE(csv.find("\nhammer,light:3+camera:2,0.5,\"0.3,0.7\",0.3,0.7,2,1,0.5,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("\nhammer,light:3+camera:2,0.5,carefully,0.3,0.7,1,1,1,"), std::string::npos) << csv;
  json r = results_json(rep);
  ASSERT_EQ(r["cells"].size(), 2u);
  EXPECT_EQ(r["cells"][0]["policy_errors"], 0);
  EXPECT_EQ(r["cells"][1]["policy_errors"], 1);
  EXPECT_EQ(r["cells"][1]["episodes"], 1);
  EXPECT_EQ(r["policy_errors"], 1);
  EXPECT_NE(csv.find(",0,1.41421,1.41421\n"), std::string::npos) << csv;  // no policy error, both sd sqrt(2)
  EXPECT_NE(csv.find(",1,0,0\n"), std::string::npos) << csv;        // one policy error, one episode: no spread
  EXPECT_EQ(r["cells"][0]["returns"], json({-3.0, -2.0}));
  EXPECT_DOUBLE_EQ(r["cells"][0]["returns_sd"][0].get<double>(), std::sqrt(2.0));
  EXPECT_EQ(r["cells"][1]["returns_sd"], json({0.0, 0.0}));  // the policy error's episode is not in the spread
  EXPECT_EQ(r["cells"][0]["ci95"].size(), 2u);
  ASSERT_EQ(r["fronts"].size(), 1u);
  EXPECT_EQ(r["fronts"][0]["points"].size(), 2u);
  EXPECT_EQ(r["fronts"][0]["labels"], json({"0.3,0.7", "carefully"}));
  EXPECT_GT(r["fronts"][0]["hypervolume"].get<double>(), 0);
  // The step between the two preferences, on the one seed both finished: (-1, -1) - (-2, -1).
  ASSERT_EQ(r["preference_steps"].size(), 1u);
  EXPECT_EQ(r["preference_steps"][0]["from"], "0.3,0.7");
  EXPECT_EQ(r["preference_steps"][0]["to"], "carefully");
  EXPECT_EQ(r["preference_steps"][0]["pairs"], 1);
  EXPECT_EQ(r["preference_steps"][0]["mean"], json({1.0, 0.0}));
  EXPECT_EQ(r["preference_steps"][0]["se"], json({0.0, 0.0}));
  s.grid.preferences.pop_back();
  EXPECT_FALSE(results_json(eval::summarize(s.grid, {eps[0], eps[1]})).contains("preference_steps"));
}

std::string temp_dir() {
  std::string t = (fs::temp_directory_path() / "sieve-evaljobs-XXXXXX").string();
  std::vector<char> buf(t.begin(), t.end());
  buf.push_back('\0');
  EXPECT_NE(::mkdtemp(buf.data()), nullptr);
  return buf.data();
}

TEST(EpisodeVideo, WritesAWebmOpenCvDecodes) {
  const std::string dir = temp_dir();
  VideoOptions vo;
  vo.size = 64;
  vo.overlay = true;
  {
    EpisodeVideo v(dir + "/0.webm", vo);
    std::vector<uint8_t> front(64 * 64 * 3), wrist(64 * 64 * 3, 200);
    for (int f = 0; f < 12; ++f) {
      for (size_t i = 0; i < front.size(); ++i) front[i] = static_cast<uint8_t>(i * 7 + f * 20);
      v.add_frame(front.data(), wrist.data(), {0, 5, 64, 100});
    }
    v.finish();
  }
  EXPECT_EQ(count_webm_frames(dir + "/0.webm"), 12);
  { EpisodeVideo unfinished(dir + "/1.webm", vo); }  // no frames, never finished: no file
  {
    EpisodeVideo aborted(dir + "/2.webm", vo);
    std::vector<uint8_t> px(64 * 64 * 3, 50);
    aborted.add_frame(px.data(), px.data(), {});
  }  // destroyed without finish(): the temporary file is removed
  size_t files = 0;
  for (auto& e : fs::directory_iterator(dir)) {
    ++files;
    EXPECT_EQ(e.path().filename(), "0.webm");
  }
  EXPECT_EQ(files, 1u);
  EXPECT_EQ(count_webm_frames(dir + "/missing.webm"), 0);
  EXPECT_THROW(EpisodeVideo(dir + "/x.webm", VideoOptions{60, 20, false, 8}), std::invalid_argument);
  fs::remove_all(dir);
}

JobSpec small_spec(int episodes = 1, int videos = 0) {
  return parse_job_request(R"({"tasks": ["button-press"], "episodes": )" + std::to_string(episodes) +
                           R"(, "videos": )" + std::to_string(videos) + "}");
}

TEST(JobRunner, QueueLimitCancelAndRequeue) {
  auto store = std::shared_ptr<JobStore>(open_sqlite_store(""));
  RunnerOptions ro;
  ro.max_queued = 2;
  std::string a, b;
  {
    JobRunner r(store, ro);  // no model attached: nothing runs, jobs stay queued
    a = r.submit(small_spec()).id;
    b = r.submit(small_spec()).id;
    try {
      r.submit(small_spec());
      FAIL() << "a third job was queued past the limit";
    } catch (const ApiError& e) {
      EXPECT_EQ(e.status, 429);
      EXPECT_GT(e.retry_after_s, 0);
    }
    EXPECT_EQ(r.queued(), 2u);
    auto c = r.cancel(a);
    ASSERT_TRUE(c);
    EXPECT_EQ(c->status, "cancelled");
    EXPECT_FALSE(c->finished.empty());
    EXPECT_EQ(r.cancel(a)->status, "cancelled");  // idempotent
    EXPECT_FALSE(r.cancel("e-unknown"));
    EXPECT_EQ(r.queued(), 1u);
    auto list = r.list_json();
    ASSERT_EQ(list["evaluations"].size(), 2u);
    EXPECT_EQ(list["evaluations"][0]["id"], b);  // newest first
    EXPECT_FALSE(list["evaluations"][0].contains("results"));
    auto j = r.job_json(b, true);
    ASSERT_TRUE(j);
    EXPECT_EQ((*j)["status"], "queued");
    EXPECT_TRUE((*j)["started"].is_null());
    EXPECT_TRUE((*j)["progress"]["eta_s"].is_null());
    EXPECT_EQ((*j)["progress"]["total"], 1);
    EXPECT_EQ((*j)["results"]["cells"].size(), 1u);
    EXPECT_FALSE(r.job_json("e-unknown", false));
  }
  JobRunner again(store, ro);  // a restarted server queues what was queued, not what was cancelled
  EXPECT_EQ(again.queued(), 1u);
  EXPECT_EQ(again.job_json(b, false).value()["status"], "queued");
}

std::vector<std::string> all_instructions() {
  std::vector<std::string> out;
  for (auto& name : sim::all_task_names())
    for (auto& s : sim::make_task(name)->instructions()) out.push_back(s);
  return out;
}

TEST(JobRunner, RunsAJobWithAVideoAndResumesWithoutRepeats) {
  const std::string dir = temp_dir();
  auto store = std::shared_ptr<JobStore>(open_sqlite_store(dir + "/jobs.sqlite"));
  RunnerOptions ro;
  ro.video_dir = dir + "/videos";
  ro.video_size = 64;
  auto engine = std::make_shared<Engine>(random_model(policy::PolicyConfig{}, 1, all_instructions()), EngineOptions{});
  engine->start();
  // A job interrupted after its first episode: stored as running with episode 0 done.
  JobSpec spec = small_spec(2, 1);
  JobRecord rec;
  rec.id = "e-resumed";
  rec.status = "running";
  rec.created = iso_now();
  rec.started = rec.created;
  rec.grid_json = job_spec_to_json(spec).dump();
  rec.total = 2;
  store->create(rec);
  EpisodeRecord first;
  first.n = 0;
  first.episode = ep(0, 0, false, 123, {-5, -1});  // a marker: a re-run would overwrite it
  store->append_episode(rec.id, first);

  JobRunner r(store, ro);
  EXPECT_EQ(r.queued(), 1u);
  r.attach(engine);
  std::string fresh = r.submit(small_spec(1, 1)).id;
  auto wait_done = [&](const std::string& id) {
    for (int i = 0; i < 1200; ++i) {
      auto j = r.job_json(id, false).value();
      if (j["status"] == "done" || j["status"] == "failed") return j;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return r.job_json(id, false).value();
  };
  auto j1 = wait_done(rec.id);
  EXPECT_EQ(j1["status"], "done") << j1.dump();
  EXPECT_EQ(j1["progress"]["done"], 2);
  EXPECT_EQ(j1["progress"]["eta_s"], 0.0);
  auto eps = store->episodes(rec.id);
  ASSERT_EQ(eps.size(), 2u);
  EXPECT_EQ(eps[0].episode.length, 123);  // the stored episode was not run again
  EXPECT_FALSE(eps[0].video);             // nor recorded
  EXPECT_EQ(eps[1].episode.episode, 1);
  auto j2 = wait_done(fresh);
  EXPECT_EQ(j2["status"], "done") << j2.dump();
  auto e2 = store->episodes(fresh);
  ASSERT_EQ(e2.size(), 1u);
  EXPECT_TRUE(e2[0].video);
  std::string path = r.video_path(fresh, 0);
  EXPECT_EQ(path, dir + "/videos/" + fresh + "/0.webm");
  EXPECT_EQ(count_webm_frames(path), e2[0].episode.length);  // one frame per step
  EXPECT_EQ(r.video_path(fresh, 1), "");
  auto ej = r.episodes_json(fresh).value();
  ASSERT_EQ(ej["episodes"].size(), 1u);
  EXPECT_EQ(ej["episodes"][0]["task"], "button-press");
  EXPECT_EQ(ej["episodes"][0]["video"], true);
  r.stop();
  engine->stop();
  fs::remove_all(dir);
}

TEST(JobRequest, VideosOfFailures) {
  auto first = [](const std::string& videos) {
    return parse_job_request(R"({"tasks": ["button-press"], "episodes": 4, "videos": )" + videos + "}");
  };
  auto a = first(R"("failures")");
  EXPECT_EQ(a.videos, 0);
  EXPECT_TRUE(a.video_failures);
  auto b = first(R"({"first": 9, "failures": true})");
  EXPECT_EQ(b.videos, 4) << "capped at the episodes per cell";
  EXPECT_TRUE(b.video_failures);
  auto c = first("2");
  EXPECT_EQ(c.videos, 2);
  EXPECT_FALSE(c.video_failures);
  auto back = job_spec_from_json("", job_spec_to_json(b).dump());
  EXPECT_EQ(back.videos, 4);
  EXPECT_TRUE(back.video_failures);
  auto status = [&](const std::string& v) {
    try {
      first(v);
    } catch (const ApiError& e) {
      return e.status;
    }
    return 0;
  };
  EXPECT_EQ(status(R"("all")"), 422);
  EXPECT_EQ(status(R"({"failures": "yes"})"), 400);
  EXPECT_EQ(status(R"({"last": 2})"), 400);
  EXPECT_EQ(status("true"), 400);
  EXPECT_EQ(status("-1"), 422);
}

// With "failures", a video is kept exactly for the episodes that failed (and the first N).
TEST(JobRunner, RecordsTheFailuresAndDropsTheSuccesses) {
  const std::string dir = temp_dir();
  auto store = std::shared_ptr<JobStore>(open_sqlite_store(""));
  RunnerOptions ro;
  ro.video_dir = dir + "/videos";
  ro.video_size = 64;
  auto engine = std::make_shared<Engine>(load_model(sieve_path("models/default.ckpt")), EngineOptions{});
  engine->start();
  JobRunner r(store, ro);
  r.attach(engine);
  // The shipped policy presses the button almost always and fails the hammer often.
  auto spec = parse_job_request(R"({"tasks": ["button-press", "hammer"], "episodes": 6, "seed": 7000,
                                    "videos": {"first": 1, "failures": true}})");
  const std::string id = r.submit(spec).id;
  for (int i = 0; i < 3000; ++i) {
    auto j = r.job_json(id, false).value();
    if (j["status"] == "done" || j["status"] == "failed") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(r.job_json(id, false).value()["status"], "done");
  auto eps = store->episodes(id);
  ASSERT_EQ(eps.size(), 12u);
  int successes = 0, failures = 0;
  for (const auto& e : eps) {
    const bool first = e.episode.episode == 0;
    EXPECT_EQ(e.video, first || !e.episode.success) << "episode n=" << e.n << " success " << e.episode.success;
    const std::string path = dir + "/videos/" + id + "/" + std::to_string(e.n) + ".webm";
    EXPECT_EQ(fs::exists(path), e.video) << path;
    if (e.video) {
      EXPECT_EQ(count_webm_frames(path), e.episode.length) << path;
    }
    if (!first) (e.episode.success ? successes : failures)++;
  }
  EXPECT_GT(successes, 0) << "no success to drop a video of";
  EXPECT_GT(failures, 0) << "no failure to keep a video of";
  for (const auto& f : fs::directory_iterator(dir + "/videos/" + id))
    EXPECT_EQ(f.path().filename().string().find(".tmp."), std::string::npos) << "a dropped video left " << f.path();
  r.stop();
  engine->stop();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace sieve::server
