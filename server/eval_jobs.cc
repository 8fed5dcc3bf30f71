// Evaluation jobs: request parsing, the runner, JSON and CSV; see eval_jobs.h.
#include "server/eval_jobs.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <random>
#include <sstream>
#include <utility>

#include "common/files.h"
#include "eval/grid_spec.h"
#include "server/api_error.h"
#include "server/video.h"
#include "sim/env.h"
#include "sim/task.h"

namespace sieve::server {
namespace {

using nlohmann::json;

[[noreturn]] void bad(const std::string& msg) { throw api_error(400, msg); }
[[noreturn]] void invalid(const std::string& msg) { throw api_error(422, msg); }

const json& need_array(const json& j, const std::string& field) {
  if (!j.is_array()) bad("'" + field + "' must be an array, got " + std::string(j.type_name()));
  if (j.empty()) invalid("'" + field + "' must not be empty");
  if (j.size() > kMaxGridAxis) invalid("'" + field + "' has more than " + std::to_string(kMaxGridAxis) + " entries");
  return j;
}

double need_number(const json& j, const std::string& field) {
  if (!j.is_number()) bad("'" + field + "' must be a number, got " + std::string(j.type_name()));
  double v = j.get<double>();
  if (!std::isfinite(v)) bad("'" + field + "' must be finite");
  return v;
}

int64_t need_integer(const json& j, const std::string& field) {
  if (!j.is_number_integer()) bad("'" + field + "' must be an integer, got " + std::string(j.type_name()));
  if (j.is_number_unsigned() && j.get<uint64_t>() > static_cast<uint64_t>(INT64_MAX))
    invalid("'" + field + "' is out of range");
  return j.get<int64_t>();
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string new_job_id() {
  static std::mt19937_64 rng{std::random_device{}() ^
                             static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count())};
  static std::mutex mu;
  std::lock_guard<std::mutex> lk(mu);
  char buf[32];
  std::snprintf(buf, sizeof buf, "e-%012llx", static_cast<unsigned long long>(rng() & 0xffffffffffffull));
  return buf;
}

// Preference weights are floats in the grid; report them rounded (0.9, not 0.8999999761).
json weights(const std::array<float, 2>& w) {
  return {std::round(w[0] * 1e6) / 1e6, std::round(w[1] * 1e6) / 1e6};
}

bool is_final(const std::string& status) {
  return status == "done" || status == "cancelled" || status == "failed";
}

// Records an episode as WebM; a failure to encode costs the video, never the episode. With
// `keep` set, the finished episode decides whether the file is kept (videos of failures: every
// episode is recorded and a success's file is dropped unwritten).
class VideoRecorder : public eval::EpisodeRecorder {
 public:
  VideoRecorder(const std::string& path, VideoOptions opt, std::function<void()> on_written,
                std::function<bool(const eval::EvalEpisode&)> keep = {})
      : video_(path, opt), size_(opt.size), path_(path), on_written_(std::move(on_written)), keep_(std::move(keep)) {}
  void step(sim::Env& env, const std::vector<int>& kept) override {
    if (failed_) return;
    try {
      auto front = env.render_camera("front", size_);
      auto wrist = env.render_camera("wrist", size_);
      video_.add_frame(front.data(), wrist.data(), kept);
    } catch (const std::exception& e) {
      fail(e.what());
    }
  }
  void finish(const eval::EvalEpisode& e) override {
    if (failed_) return;
    if (keep_ && !keep_(e)) return;  // the temporary file goes with video_
    try {
      video_.finish();
      on_written_();
    } catch (const std::exception& e) {
      fail(e.what());
    }
  }

 private:
  void fail(const char* what) {
    failed_ = true;
    std::fprintf(stderr, "evaluation video %s not written: %s\n", path_.c_str(), what);
  }
  EpisodeVideo video_;
  int size_;
  std::string path_;
  std::function<void()> on_written_;
  std::function<bool(const eval::EvalEpisode&)> keep_;
  bool failed_ = false;
};

// "policy": {"url", "protocol"?, "headers"?: {name: value}, "timeout_ms"?, "retries"?,
// "action_map"?, "image_size"?, "oft"?, "unnorm_key"?, "max_consecutive_errors"?}.
eval::RemotePolicy parse_job_policy(const json& j) {
  if (!j.is_object()) bad("'policy' must be an object {\"url\", \"protocol\", \"headers\"?}");
  static const std::vector<std::string> known = {"url", "protocol", "headers", "timeout_ms", "retries", "action_map",
                                                 "image_size", "oft", "unnorm_key", "max_consecutive_errors"};
  for (auto& [k, v] : j.items())
    if (std::find(known.begin(), known.end(), k) == known.end()) bad("unknown field 'policy." + k + "'");
  eval::RemotePolicy p;
  if (!j.contains("url") || !j["url"].is_string()) bad("'policy.url' must be a string such as \"http://host:8000\"");
  p.url = j["url"].get<std::string>();
  if (p.url.size() > 2048) invalid("'policy.url' is longer than 2048 bytes");
  auto integer = [&](const char* k, int* out) {
    if (!j.contains(k)) return;
    const int64_t v = need_integer(j[k], std::string("policy.") + k);
    if (v < INT32_MIN || v > INT32_MAX) invalid(std::string("'policy.") + k + "' is out of range");
    *out = static_cast<int>(v);
  };
  try {
    if (j.contains("protocol")) {
      if (!j["protocol"].is_string()) bad("'policy.protocol' must be \"sieve\" or \"openvla\"");
      const std::string proto = j["protocol"].get<std::string>();
      if (proto == "sieve") p.protocol = eval::RemoteProtocol::kSieve;
      else if (proto == "openvla") p.protocol = eval::RemoteProtocol::kOpenVla;
      else invalid("'policy.protocol' must be \"sieve\" or \"openvla\"");
    }
    if (j.contains("headers")) {
      if (!j["headers"].is_object()) bad("'policy.headers' must be an object name -> value");
      for (auto& [k, v] : j["headers"].items()) {
        if (!v.is_string()) bad("'policy.headers' values must be strings");
        p.headers.push_back(eval::parse_header_line(k + ": " + v.get<std::string>()));
      }
    }
    integer("timeout_ms", &p.timeout_ms);
    integer("retries", &p.retries);
    integer("image_size", &p.image_size);
    integer("max_consecutive_errors", &p.max_consecutive_errors);
    if (j.contains("action_map")) {
      if (!j["action_map"].is_string()) bad("'policy.action_map' must be a string");
      p.action_map = eval::parse_action_map(j["action_map"].get<std::string>());
    }
    if (j.contains("oft")) {
      if (!j["oft"].is_boolean()) bad("'policy.oft' must be a boolean");
      p.openvla_oft = j["oft"].get<bool>();
    }
    if (j.contains("unnorm_key")) {
      if (!j["unnorm_key"].is_string()) bad("'policy.unnorm_key' must be a string");
      p.unnorm_key = j["unnorm_key"].get<std::string>();
    }
    p.validate();
  } catch (const std::invalid_argument& e) {
    invalid(std::string("policy: ") + e.what());
  }
  return p;
}

// The stored form of a remote policy: as eval::describe_remote shows it (no header values, no
// URL query), which policy_from_json reads back without the credentials.
// Headers or a URL query: what is kept in memory only, never stored.
bool has_credentials(const eval::RemotePolicy& p) {
  return !p.headers.empty() || !eval::parse_policy_url(p.url).query.empty();
}

json policy_to_json(const eval::RemotePolicy& p) {
  json d = eval::describe_remote(p);
  d["credentials"] = has_credentials(p);
  return d;
}

eval::RemotePolicy policy_from_json(const json& d) {
  eval::RemotePolicy p;
  p.url = d.at("url").get<std::string>();
  p.protocol = d.at("protocol").get<std::string>() == "openvla" ? eval::RemoteProtocol::kOpenVla
                                                                 : eval::RemoteProtocol::kSieve;
  p.timeout_ms = d.value("timeout_ms", p.timeout_ms);
  p.retries = d.value("retries", p.retries);
  p.action_map = eval::parse_action_map(d.value("action_map", std::string("auto")));
  p.image_size = d.value("image_size", 0);
  p.openvla_oft = d.value("oft", false);
  p.unnorm_key = d.value("unnorm_key", std::string());
  p.max_consecutive_errors = d.value("max_consecutive_errors", p.max_consecutive_errors);
  return p;
}

}  // namespace

JobSpec parse_job_request(const std::string& body) {
  json j;
  try {
    j = json::parse(body);
  } catch (const json::exception& e) {
    bad(std::string("malformed JSON: ") + e.what());
  }
  if (!j.is_object()) bad("the body must be a JSON object, got " + std::string(j.type_name()));
  static const std::vector<std::string> known = {"name",     "tasks", "suite",  "perturbations", "keep_ratios",
                                                 "preferences", "episodes", "seed", "videos", "overlay", "policy"};
  for (auto& [k, v] : j.items())
    if (std::find(known.begin(), known.end(), k) == known.end()) bad("unknown field '" + k + "'");
  JobSpec s;
  auto& g = s.grid;
  if (j.contains("name") && !j["name"].is_null()) {
    if (!j["name"].is_string()) bad("'name' must be a string");
    s.name = j["name"].get<std::string>();
    if (s.name.size() > 200) bad("'name' is longer than 200 bytes");
  }
  const bool has_tasks = j.contains("tasks") && !j["tasks"].is_null();
  const bool has_suite = j.contains("suite") && !j["suite"].is_null();
  if (has_tasks == has_suite) bad("give exactly one of 'tasks' (a list of task names) and 'suite' (mw8, goal or all)");
  try {
    if (has_suite) {
      if (!j["suite"].is_string()) bad("'suite' must be a string");
      std::string suite = j["suite"].get<std::string>();
      const auto& suites = sim::suite_names();
      if (suite != "all" && std::find(suites.begin(), suites.end(), suite) == suites.end())
        invalid("unknown suite '" + suite.substr(0, 60) + "'; valid: mw8, goal, all");
      g.tasks = sim::resolve_tasks(suite);
    } else {
      for (const auto& t : need_array(j["tasks"], "tasks")) {
        if (!t.is_string()) bad("'tasks' must hold task names (strings)");
        std::string name = t.get<std::string>();
        sim::make_task(name);  // throws invalid_argument listing the valid names
        if (std::find(g.tasks.begin(), g.tasks.end(), name) != g.tasks.end()) invalid("task '" + name + "' is listed twice");
        g.tasks.push_back(name);
      }
    }
    if (j.contains("perturbations")) {
      g.perturbations.clear();
      for (const auto& p : need_array(j["perturbations"], "perturbations")) {
        if (!p.is_string()) bad("'perturbations' must hold strings such as \"none\", \"light:3\", \"light:3+layout:1\"");
        g.perturbations.push_back(eval::parse_perturbation_entry(p.get<std::string>()));
      }
    } else {
      g.perturbations = {sim::Perturbation{}};
    }
    g.keep_ratios = {0.5};
    if (j.contains("keep_ratios")) {
      g.keep_ratios.clear();
      for (const auto& k : need_array(j["keep_ratios"], "keep_ratios")) {
        double v = need_number(k, "keep_ratios[]");
        if (!(v > 0 && v <= 1)) invalid("keep ratios must lie in (0, 1], got " + std::to_string(v));
        g.keep_ratios.push_back(v);
      }
    }
    if (j.contains("preferences")) {
      g.preferences.clear();
      for (const auto& p : need_array(j["preferences"], "preferences")) {
        if (p.is_string()) {
          g.preferences.push_back(eval::parse_preference_item(p.get<std::string>()));
        } else if (p.is_array()) {
          if (p.size() != 2) invalid("a preference given as weights must be [efficiency, safety]");
          g.preferences.push_back(
              eval::preference_from_weights(need_number(p[0], "preferences[][0]"), need_number(p[1], "preferences[][1]")));
        } else {
          bad("'preferences' must hold words (\"carefully\") or weight pairs ([0.3, 0.7])");
        }
      }
    }
  } catch (const std::invalid_argument& e) {
    invalid(e.what());
  }
  g.episodes = 5;
  if (j.contains("episodes")) {
    int64_t e = need_integer(j["episodes"], "episodes");
    if (e < 1 || e > kMaxEpisodesPerCell)
      invalid("'episodes' must be 1.." + std::to_string(kMaxEpisodesPerCell) + " per cell");
    g.episodes = static_cast<int>(e);
  }
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned()) bad("'seed' must be a non-negative integer");
    g.seed = j["seed"].get<uint64_t>();
    if (g.seed > (1ull << 53)) invalid("'seed' must be at most 2^53");
  }
  // "videos": N (the first N episodes of each cell), "failures" (every failed episode), or
  // {"first": N, "failures": true} (both).
  if (j.contains("videos") && !j["videos"].is_null()) {
    const json& v = j["videos"];
    auto first = [&](const json& n, const char* field) {
      int64_t x = need_integer(n, field);
      if (x < 0 || x > kMaxEpisodesPerCell) invalid(std::string("'") + field + "' must be 0.." +
                                                    std::to_string(kMaxEpisodesPerCell));
      s.videos = static_cast<int>(std::min<int64_t>(x, g.episodes));
    };
    const char* shape = "'videos' must be a count of episodes per cell, \"failures\", or {\"first\": N, \"failures\": true}";
    if (v.is_string()) {
      if (v.get<std::string>() != "failures") invalid(shape);
      s.video_failures = true;
    } else if (v.is_object()) {
      for (auto& [k, x] : v.items())
        if (k != "first" && k != "failures") bad("unknown field 'videos." + k + "'");
      if (v.contains("first")) first(v["first"], "videos.first");
      if (v.contains("failures")) {
        if (!v["failures"].is_boolean()) bad("'videos.failures' must be a boolean");
        s.video_failures = v["failures"].get<bool>();
      }
    } else if (v.is_number()) {
      first(v, "videos");
    } else {
      bad(shape);
    }
  }
  if (j.contains("overlay")) {
    if (!j["overlay"].is_boolean()) bad("'overlay' must be a boolean");
    s.overlay = j["overlay"].get<bool>();
  }
  if (j.contains("policy") && !j["policy"].is_null()) s.policy = parse_job_policy(j["policy"]);
  if (g.total_episodes() > kMaxGridEpisodes)
    invalid("the grid has " + std::to_string(g.total_episodes()) + " episodes; the limit is " +
            std::to_string(kMaxGridEpisodes));
  try {
    g.validate();
  } catch (const std::invalid_argument& e) {
    invalid(e.what());
  }
  return s;
}

json job_spec_to_json(const JobSpec& s) {
  const auto& g = s.grid;
  json perts = json::array(), prefs = json::array();
  for (const auto& p : g.perturbations) perts.push_back(p.to_string());
  for (const auto& p : g.preferences) prefs.push_back({{"label", p.label}, {"w", weights(p.w)}});
  json j = {{"tasks", g.tasks},     {"perturbations", perts}, {"keep_ratios", g.keep_ratios},
            {"preferences", prefs}, {"episodes", g.episodes}, {"seed", g.seed},
            {"videos", s.videos},   {"video_failures", s.video_failures},
            {"overlay", s.overlay}, {"exec_steps", g.exec_steps}};
  if (s.policy) j["policy"] = policy_to_json(*s.policy);
  return j;
}

JobSpec job_spec_from_json(const std::string& name, const std::string& grid_json) {
  json j = json::parse(grid_json);
  JobSpec s;
  s.name = name;
  auto& g = s.grid;
  g.tasks = j.at("tasks").get<std::vector<std::string>>();
  g.perturbations.clear();
  for (const auto& p : j.at("perturbations")) g.perturbations.push_back(sim::Perturbation::parse(p.get<std::string>()));
  g.keep_ratios = j.at("keep_ratios").get<std::vector<double>>();
  g.preferences.clear();
  for (const auto& p : j.at("preferences")) {
    eval::PreferenceSpec ps;
    ps.label = p.at("label").get<std::string>();
    ps.w = {p.at("w").at(0).get<float>(), p.at("w").at(1).get<float>()};
    g.preferences.push_back(ps);
  }
  g.episodes = j.at("episodes").get<int>();
  g.seed = j.at("seed").get<uint64_t>();
  g.exec_steps = j.value("exec_steps", 2);
  s.videos = j.value("videos", 0);
  s.video_failures = j.value("video_failures", false);
  s.overlay = j.value("overlay", false);
  if (j.contains("policy")) {
    s.policy = policy_from_json(j["policy"]);
    s.policy_credentials = j["policy"].value("credentials", false);
  }
  return s;
}

json results_json(const eval::EvalReport& r) {
  json cells = json::array(), fronts = json::array();
  for (const auto& c : r.cells)
    cells.push_back({{"task", c.task},
                     {"perturbation", c.perturbation},
                     {"keep_ratio", c.keep_ratio},
                     {"preference", {{"label", c.preference.label}, {"w", weights(c.preference.w)}}},
                     {"episodes", c.episodes},
                     {"successes", c.successes},
                     {"success_rate", c.success_rate},
                     {"ci95", {c.ci95.first, c.ci95.second}},
                     {"returns", {c.returns[0], c.returns[1]}},
                     {"returns_sd", {c.returns_sd[0], c.returns_sd[1]}},
                     {"mean_length", c.mean_length},
                     {"mean_kept_tokens", c.mean_kept_tokens},
                     {"policy_errors", c.policy_errors},
                     {"failed_seeds", c.failed_seeds}});
  for (const auto& f : r.fronts) {
    json pts = json::array();
    for (const auto& p : f.points) pts.push_back({p[0], p[1]});
    fronts.push_back({{"task", f.task},
                      {"perturbation", f.perturbation},
                      {"keep_ratio", f.keep_ratio},
                      {"points", pts},
                      {"labels", f.labels},
                      {"hypervolume", f.hypervolume},
                      {"expected_utility", f.expected_utility},
                      {"reference", eval::kHvReference}});
  }
  json out = {{"cells", cells},
              {"fronts", fronts},
              {"policy_errors", r.policy_errors()},
              {"objectives", {"efficiency", "safety"}},
              {"hypervolume_reference", eval::kHvReference},
              {"expected_utility_weights", "50 equally spaced weights (1,0) .. (0,1)"}};
  if (!r.steps.empty()) {  // two preferences or more: neighbours compared on the episodes both finished
    json steps = json::array();
    for (const auto& s : r.steps)
      steps.push_back({{"perturbation", s.perturbation},
                       {"keep_ratio", s.keep_ratio},
                       {"from", s.from},
                       {"to", s.to},
                       {"pairs", s.pairs},
                       {"tasks", s.tasks},
                       {"mean", {s.mean[0], s.mean[1]}},
                       {"se", {s.se[0], s.se[1]}}});
    out["preference_steps"] = steps;
  }
  return out;
}

std::string results_csv(const eval::EvalReport& r) {
  std::ostringstream o;
  o << "task,perturbation,keep_ratio,preference,w_efficiency,w_safety,episodes,successes,success_rate,"
       "ci95_low,ci95_high,return_efficiency,return_safety,mean_length,mean_kept_tokens,policy_errors,return_efficiency_sd,"
       "return_safety_sd\n";
  char buf[256];
  for (const auto& c : r.cells) {
    std::snprintf(buf, sizeof buf, "%g,%g,%g,%d,%d,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g", c.keep_ratio, c.preference.w[0],
                  c.preference.w[1], c.episodes, c.successes, c.success_rate, c.ci95.first, c.ci95.second,
                  c.returns[0], c.returns[1], c.mean_length, c.mean_kept_tokens);
    std::string s = buf;
    // keep_ratio goes before the preference label.
    size_t comma = s.find(',');
    o << csv_field(c.task) << ',' << csv_field(c.perturbation) << ',' << s.substr(0, comma) << ','
      << csv_field(c.preference.label) << s.substr(comma) << ',' << c.policy_errors;
    std::snprintf(buf, sizeof buf, ",%.6g,%.6g\n", c.returns_sd[0], c.returns_sd[1]);  // after the older columns
    o << buf;
  }
  return o.str();
}

// ---- the runner ----

namespace {

std::string default_replica_name() {
  char host[256] = {0};
  if (gethostname(host, sizeof host - 1) != 0) std::snprintf(host, sizeof host, "host");
  std::random_device rd;
  char buf[320];
  std::snprintf(buf, sizeof buf, "%s-%d-%04x", host, static_cast<int>(getpid()), rd() & 0xffffu);
  return buf;
}

constexpr const char* kNoCredentials =
    "the remote policy's headers and URL query are kept in the memory of the server that took the job, and that "
    "server restarted or stopped since: submit it again";

// Errors of a job store that cannot be reached: the first is said, then one a minute while
// they last. failed() says one; ok() ends the run of errors and says whether there was one.
class StoreErrors {
 public:
  explicit StoreErrors(const char* doing) : doing_(doing) {}
  void failed(const std::exception& e) {
    const auto now = std::chrono::steady_clock::now();
    if (count_++ == 0 || now - last_ > std::chrono::minutes(1)) {
      std::fprintf(stderr, "evaluation jobs: cannot %s (%d tries so far): %s\n", doing_, count_, e.what());
      last_ = now;
    }
  }
  bool ok() { return std::exchange(count_, 0) > 0; }

 private:
  const char* doing_;
  int count_ = 0;
  std::chrono::steady_clock::time_point last_{};
};

// The grid's cell count and episodes per cell (the units' layout).
std::pair<int64_t, int64_t> grid_shape(const JobSpec& spec) {
  return {static_cast<int64_t>(eval::grid_cells(spec.grid).size()), spec.grid.episodes};
}

}  // namespace

JobRunner::JobRunner(std::shared_ptr<JobStore> store, RunnerOptions opt)
    : store_(std::move(store)), opt_(std::move(opt)) {
  if (opt_.workers < 1) throw std::invalid_argument("evaluation workers must be >= 1");
  if (!(opt_.lease_s > 0) || !(opt_.heartbeat_s > 0) || opt_.heartbeat_s * 2 > opt_.lease_s)
    throw std::invalid_argument("the job lease must be positive and at least twice the heartbeat");
  if (opt_.replica.empty()) opt_.replica = default_replica_name();
  store_->renew(opt_.replica, opt_.lease_s);  // known alive before it pins any job
  if (!store_->shared()) {
    // This process owns the file: what an earlier process held is free now, and jobs that
    // only it could run (credentials in its memory) cannot run any more.
    store_->release_all("");
    store_->fail_orphans(opt_.replica, 0, kNoCredentials);
  }
  // Jobs stored by schema 2 have no units yet.
  for (const auto& j : store_->list())
    if (j.status == "queued" || j.status == "running") {
      try {
        auto [cells, per_cell] = grid_shape(job_spec_from_json(j.name, j.grid_json));
        store_->add_units(j.id, cells, per_cell);
      } catch (const std::exception& e) {
        store_->set_status(j.id, "failed", "", iso_now(), std::string("unreadable grid: ") + e.what());
      }
    }
  for (int k = 0; k < opt_.workers; ++k) lanes_.push_back(std::make_unique<Lane>());
  for (auto& l : lanes_) {
    Lane* lane = l.get();
    lane->thread = std::thread([this, lane] { lane_loop(*lane); });
  }
  heartbeat_ = std::thread([this] { heartbeat_loop(); });
}

JobRunner::~JobRunner() { stop(); }

void JobRunner::attach(std::shared_ptr<Engine> engine) {
  {
    std::lock_guard<std::mutex> lk(mu_);
    engine_ = std::move(engine);
  }
  cv_.notify_all();
}

void JobRunner::stop() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (auto& l : lanes_)
    if (l->thread.joinable()) l->thread.join();
  if (heartbeat_.joinable()) heartbeat_.join();
  if (released_.exchange(true)) return;  // stop() runs again from the destructor
  try {
    store_->release_all(opt_.replica);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "evaluation jobs: could not free this server's leases (they expire): %s\n", e.what());
  }
}

size_t JobRunner::queued() const { return store_->waiting(); }

JobRecord JobRunner::submit(const JobSpec& spec) {
  JobRecord r;
  r.id = new_job_id();
  r.name = spec.name;
  r.status = "queued";
  r.created = iso_now();
  r.grid_json = job_spec_to_json(spec).dump();
  r.total = static_cast<int64_t>(spec.grid.total_episodes());
  std::tie(r.cells, r.per_cell) = grid_shape(spec);
  if (spec.policy && has_credentials(*spec.policy)) r.pinned = opt_.replica;
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (stopping_) throw api_error(503, "the server is shutting down", 1);
    const size_t waiting = store_->waiting();
    if (waiting >= opt_.max_queued)
      throw api_error(429, std::to_string(waiting) + " evaluation jobs are waiting (the limit is " +
                               std::to_string(opt_.max_queued) + "); retry later",
                      30);
    if (spec.policy) secrets_[r.id] = {spec.policy->url, spec.policy->headers};
    store_->create(r);
  }
  cv_.notify_all();
  return r;
}

void JobRunner::stop_lanes_of(const std::string& job) {
  for (auto& l : lanes_)
    if (l->job == job) l->cancel = true;
}

std::optional<JobRecord> JobRunner::cancel(const std::string& id) {
  std::lock_guard<std::mutex> lk(mu_);
  auto j = store_->get(id);
  if (!j) return std::nullopt;
  if (is_final(j->status)) return j;
  store_->set_status(id, "cancelled", "", iso_now());
  secrets_.erase(id);
  stop_lanes_of(id);  // other replicas' lanes stop at their next heartbeat
  return store_->get(id);
}

void JobRunner::heartbeat_loop() {
  setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), opt_.nice);
  auto last_orphans = std::chrono::steady_clock::now();
  StoreErrors errors("renew leases");
  std::unique_lock<std::mutex> lk(mu_);
  while (!stopping_) {
    cv_.wait_for(lk, std::chrono::duration<double>(opt_.heartbeat_s), [&] { return stopping_.load(); });
    if (stopping_) break;
    lk.unlock();
    std::vector<std::string> gone;
    try {
      gone = store_->renew(opt_.replica, opt_.lease_s);
      // A replica that took a job with credentials and died: nobody else can run it.
      if (store_->shared() && std::chrono::steady_clock::now() - last_orphans > std::chrono::duration<double>(opt_.lease_s)) {
        store_->fail_orphans(opt_.replica, 3 * opt_.lease_s, kNoCredentials);
        last_orphans = std::chrono::steady_clock::now();
      }
      errors.ok();
    } catch (const std::exception& e) {
      errors.failed(e);
    }
    lk.lock();
    for (const auto& j : gone) stop_lanes_of(j);
  }
}

void JobRunner::lane_loop(Lane& lane) {
  // Lower this thread's priority (Linux: per thread); the episode threads it starts inherit it.
  setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), opt_.nice);
  std::shared_ptr<Engine> engine;
  {
    std::unique_lock<std::mutex> lk(mu_);
    cv_.wait(lk, [&] { return stopping_ || engine_; });
    if (stopping_) return;
    engine = engine_;
  }
  eval::EpisodeExecutor exec(engine->model().policy, engine->model().tokenizer, 1);
  // A shared store gets work from other replicas too, so it is polled; a store of its own
  // gets work only through submit(), which wakes the lanes.
  const auto idle = std::chrono::milliseconds(store_->shared() ? 300 : 2000);
  StoreErrors errors("claim work");
  while (!stopping_) {
    std::optional<WorkUnit> u;
    try {
      const auto t0 = std::chrono::steady_clock::now();
      u = store_->claim(opt_.replica, opt_.lease_s);
      if (u && opt_.on_claim) opt_.on_claim(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      if (errors.ok()) std::fprintf(stderr, "evaluation jobs: the job store answers again\n");
    } catch (const std::exception& e) {
      errors.failed(e);
    }
    if (!u) {
      std::unique_lock<std::mutex> lk(mu_);
      cv_.wait_for(lk, idle);
      continue;
    }
    {
      std::lock_guard<std::mutex> lk(mu_);
      lane.job = u->job;
      lane.cancel = false;
    }
    try {
      run_unit(lane, *u, *engine, exec);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "evaluation jobs: unit %lld of %s: %s\n", static_cast<long long>(u->unit), u->job.c_str(),
                   e.what());
      try {
        store_->free_unit(*u, opt_.replica, false);
      } catch (...) {
      }
    }
    std::lock_guard<std::mutex> lk(mu_);
    lane.job.clear();
    if (auto j = store_->get(u->job); j && is_final(j->status)) {
      secrets_.erase(u->job);
      remote_info_.erase(u->job);
      error_streak_.erase(u->job);
    }
  }
}

void JobRunner::run_unit(Lane& lane, const WorkUnit& u, const Engine& engine, eval::EpisodeExecutor& exec) {
  const std::string& id = u.job;
  auto job = store_->get(id);
  if (!job || is_final(job->status)) {
    store_->free_unit(u, opt_.replica, false);
    return;
  }
  auto fail = [&](const std::string& error) {
    auto now = store_->get(id);
    if (now && !is_final(now->status)) store_->set_status(id, "failed", "", iso_now(), error);
    store_->free_unit(u, opt_.replica, false);
  };
  JobSpec spec;
  try {
    spec = job_spec_from_json(job->name, job->grid_json);
  } catch (const std::exception& e) {
    fail(std::string("unreadable grid: ") + e.what());
    return;
  }
  spec.grid.workers = 1;
  if (spec.policy) {
    bool have = false;
    {
      std::lock_guard<std::mutex> lk(mu_);
      auto it = secrets_.find(id);
      if (it != secrets_.end()) {
        spec.policy->url = it->second.first;
        spec.policy->headers = it->second.second;
        have = true;
      }
    }
    if (!have && spec.policy_credentials) {
      fail(kNoCredentials);
      return;
    }
  }
  const int64_t per_cell = spec.grid.episodes;
  const int64_t lo = u.cell * per_cell + u.first, hi = lo + u.count;
  std::vector<size_t> todo;
  {
    const auto have = store_->stored(id, lo, hi);
    std::set<int64_t> stored(have.begin(), have.end());
    for (int64_t n = lo; n < hi; ++n)
      if (!stored.count(n)) todo.push_back(static_cast<size_t>(n));
  }
  const std::string dir = opt_.video_dir + "/" + id;
  std::mutex vmu;
  std::set<int64_t> videos;  // episodes whose video is written
  eval::RecorderFactory record;
  bool records = false;
  for (size_t n : todo)
    if (static_cast<int64_t>(n) % per_cell < spec.videos || spec.video_failures) records = true;
  if (records && !opt_.video_dir.empty()) {
    make_dirs(dir);
    // A process killed while encoding leaves its temporary file (<n>.webm.tmp.<pid>...); the
    // episode runs again here. Only this unit's episodes: other lanes may be encoding theirs.
    std::error_code ec;
    for (const auto& f : std::filesystem::directory_iterator(dir, ec)) {
      const std::string name = f.path().filename().string();
      for (size_t n : todo)
        if (name.rfind(std::to_string(n) + ".webm.tmp.", 0) == 0) std::filesystem::remove(f.path(), ec);
    }
    const auto& cfg = engine.model().policy.config();
    VideoOptions vo;
    vo.size = opt_.video_size - opt_.video_size % cfg.patches_per_side();
    // A remote policy's kept patches are on its own grid, which this server does not know.
    vo.overlay = spec.overlay && !spec.policy;
    vo.patch_side = cfg.patches_per_side();
    record = [&, vo](size_t cell, int episode) -> std::unique_ptr<eval::EpisodeRecorder> {
      const bool first = episode < spec.videos;
      if (!first && !spec.video_failures) return nullptr;
      int64_t n = static_cast<int64_t>(cell) * per_cell + episode;
      std::function<bool(const eval::EvalEpisode&)> keep;
      if (!first) keep = [](const eval::EvalEpisode& e) { return !e.success; };  // a policy error counts as a failure
      return std::make_unique<VideoRecorder>(dir + "/" + std::to_string(n) + ".webm", vo, [&, n] {
        std::lock_guard<std::mutex> lk(vmu);
        videos.insert(n);
      }, keep);
    };
  }
  auto last = std::chrono::steady_clock::now();
  auto on_episode = [&](const eval::EvalEpisode& e) {
    auto now = std::chrono::steady_clock::now();
    EpisodeRecord r;
    r.n = static_cast<int64_t>(e.cell) * per_cell + e.episode;
    r.episode = e;
    r.replica = opt_.replica;
    r.seconds = std::chrono::duration<double>(now - last).count();
    last = now;
    {
      std::lock_guard<std::mutex> lk(vmu);
      r.video = videos.count(r.n) > 0;
    }
    // Stored in its own transaction before it counts; a re-run episode is not stored twice.
    if (!store_->append_episode(id, r) && opt_.on_event) opt_.on_event("job_episodes_duplicate");
  };
  std::string too_many;  // set when the job's policy errors in a row reach its limit
  auto should_stop = [&] { return lane.cancel.load() || stopping_.load() || !too_many.empty(); };
  try {
    if (!todo.empty() && spec.policy) {
      // The remote is asked for its model once per job (in this process); a remote that dies
      // later shows as policy errors of the episodes, counted in a row across the job's units.
      std::optional<eval::RemoteInfo> info;
      {
        std::lock_guard<std::mutex> lk(mu_);
        if (auto it = remote_info_.find(id); it != remote_info_.end()) info = it->second;
      }
      if (!info) {
        info = eval::probe_remote(*spec.policy);
        std::lock_guard<std::mutex> lk(mu_);
        remote_info_[id] = *info;
      }
      const int limit = spec.policy->max_consecutive_errors;  // counted here, across the job's units
      auto on_remote_episode = [&](const eval::EvalEpisode& e) {
        on_episode(e);
        std::lock_guard<std::mutex> lk(mu_);
        int& streak = error_streak_[id];
        streak = e.policy_error ? streak + 1 : 0;
        if (streak >= limit && too_many.empty())
          too_many = "the policy failed " + std::to_string(streak) + " episodes in a row; the last error: " + e.error;
      };
      eval::run_remote_episodes(*spec.policy, *info, spec.grid, todo, on_remote_episode, should_stop, record);
    } else if (!todo.empty()) {
      exec.run(spec.grid, todo, on_episode, should_stop, record);
    }
  } catch (const std::exception& e) {
    fail(e.what());
    return;
  }
  if (!too_many.empty()) {
    fail(too_many);
    return;
  }
  const bool finished = static_cast<int64_t>(store_->stored(id, lo, hi).size()) == u.count;
  store_->free_unit(u, opt_.replica, finished);
  if (opt_.on_event) opt_.on_event(finished ? "job_units_finished" : "job_units_freed");
}

json JobRunner::to_json(const JobRecord& j, bool with_results) {
  json grid = json::parse(j.grid_json, nullptr, false);
  json eta = nullptr;
  if (j.status == "done") {
    eta = 0.0;
  } else if (j.status == "running") {
    // Every replica's episodes count: the job's recent rate, not this process's.
    const double rate = store_->recent_rate(j.id);
    if (rate > 0) eta = static_cast<double>(std::max<int64_t>(0, j.total - j.done)) / rate;
  }
  auto opt_str = [](const std::string& s) { return s.empty() ? json(nullptr) : json(s); };
  json out = {{"id", j.id},
              {"name", j.name},
              {"status", j.status},
              {"created", j.created},
              {"started", opt_str(j.started)},
              {"finished", opt_str(j.finished)},
              {"grid", grid},
              {"policy", grid.is_object() && grid.contains("policy")
                             ? json{{"kind", "remote"}, {"url", grid["policy"].value("url", "")},
                                    {"protocol", grid["policy"].value("protocol", "")}}
                             : json{{"kind", "local"}}},
              {"progress", {{"done", j.done}, {"total", j.total}, {"eta_s", eta}}},
              {"error", opt_str(j.error)}};
  if (with_results) {
    JobSpec spec = job_spec_from_json(j.name, j.grid_json);
    std::vector<eval::EvalEpisode> eps;
    for (auto& r : store_->episodes(j.id)) eps.push_back(r.episode);
    out["results"] = results_json(eval::summarize(spec.grid, eps));
  }
  return out;
}

std::optional<json> JobRunner::job_json(const std::string& id, bool with_results) {
  auto j = store_->get(id);
  if (!j) return std::nullopt;
  return to_json(*j, with_results);
}

json JobRunner::list_json() {
  json list = json::array();
  for (const auto& j : store_->list()) list.push_back(to_json(j, false));
  return {{"evaluations", list}};
}

std::optional<json> JobRunner::episodes_json(const std::string& id) {
  auto j = store_->get(id);
  if (!j) return std::nullopt;
  JobSpec spec = job_spec_from_json(j->name, j->grid_json);
  auto cells = eval::grid_cells(spec.grid);
  json list = json::array();
  for (const auto& r : store_->episodes(id)) {
    const auto& e = r.episode;
    if (e.cell >= cells.size()) continue;
    const auto& c = cells[e.cell];
    list.push_back({{"n", r.n},
                    {"cell", e.cell},
                    {"episode", e.episode},
                    {"seed", spec.grid.seed + static_cast<uint64_t>(e.episode)},
                    {"task", c.task},
                    {"perturbation", c.perturbation},
                    {"keep_ratio", c.keep_ratio},
                    {"preference", {{"label", c.preference.label}, {"w", weights(c.preference.w)}}},
                    {"success", e.success},
                    {"length", e.length},
                    {"returns", {e.returns[0], e.returns[1]}},
                    {"mean_kept_tokens", e.mean_kept},
                    {"seconds", r.seconds},
                    {"video", r.video},
                    {"replica", r.replica},
                    {"policy_error", e.policy_error ? json(e.error) : json(nullptr)}});
  }
  return json{{"episodes", list}};
}

std::optional<std::string> JobRunner::results_csv(const std::string& id) {
  auto j = store_->get(id);
  if (!j) return std::nullopt;
  JobSpec spec = job_spec_from_json(j->name, j->grid_json);
  std::vector<eval::EvalEpisode> eps;
  for (auto& r : store_->episodes(id)) eps.push_back(r.episode);
  return server::results_csv(eval::summarize(spec.grid, eps));
}

std::string JobRunner::video_path(const std::string& id, int64_t n) {
  if (opt_.video_dir.empty()) return "";
  for (const auto& r : store_->episodes(id))
    if (r.n == n) return r.video ? opt_.video_dir + "/" + id + "/" + std::to_string(n) + ".webm" : "";
  return "";
}

}  // namespace sieve::server
