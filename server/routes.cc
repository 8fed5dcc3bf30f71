// The route handlers of the Sieve HTTP server and its route table. See routes.h.
#include "server/routes.h"

#include <httplib.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <unordered_set>

#include "common/files.h"
#include "common/paths.h"
#include "eval/remote_policy.h"
#include "server/api_error.h"
#include "server/eval_jobs.h"
#include "server/http.h"
#include "server/image_codec.h"
#include "server/job_store.h"
#include "server/render_service.h"
#include "sim/perturb.h"
#include "sim/task.h"

namespace sieve::server {
namespace {

using nlohmann::json;

// Runs the parsing and validation of a request: what the request's own content makes the
// parsers throw (a JSON value of the wrong type, a missing key, a value out of range) is the
// client's error, a 400. Everything a handler throws after this is the server's (a 500).
template <class F>
void parse_request(F&& parse) {
  try {
    parse();
  } catch (const ApiError&) {
    throw;
  } catch (const json::exception& e) {
    throw api_error(400, std::string("bad JSON value: ") + e.what());
  } catch (const std::invalid_argument& e) {
    throw api_error(400, e.what());
  }
}

// The job id of /v1/evaluations/{id}/...
std::string job_id_of(const httplib::Request& req) { return path_segments(req.path).at(2); }

ApiError unknown_job(const std::string& id) {
  std::string shown = id.substr(0, 64);  // control bytes (a %00 in the path) would cut the message
  for (auto& c : shown)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  return api_error(404, "no evaluation job '" + shown + "'");
}

}  // namespace

Routes::Routes(const ServerOptions& opt, Metrics& metrics, const std::atomic<bool>& draining)
    : opt_(opt), metrics_(metrics), draining_(draining) {
  JobStorage storage = open_job_storage(opt_.data_dir, opt_.job_store);
  if (storage.video_dir_temporary) temp_video_dir_ = storage.video_dir;
  RunnerOptions ro;
  ro.workers = opt_.eval_workers;
  ro.max_queued = opt_.eval_queue;
  ro.nice = opt_.eval_nice;
  ro.video_dir = storage.video_dir;
  ro.lease_s = opt_.job_lease_s;
  ro.heartbeat_s = std::min(1.0, opt_.job_lease_s / 4);
  ro.replica = opt_.replica;
  ro.on_claim = [this](double s) { metrics_.job_claim(s); };
  ro.on_event = [this](const std::string& e) { metrics_.event(e); };
  jobs_ = std::make_unique<JobRunner>(storage.store, ro);
  jobs_description_ = storage.store->describe() + (storage.store->shared() ? " (shared)" : " (this server's own)") +
                      ", replica " + jobs_->replica() + ", " + std::to_string(ro.workers) + " lane(s)";
  render_ = std::make_unique<RenderService>();
}

Routes::~Routes() {
  stop();
  jobs_.reset();
  render_.reset();
  if (!temp_video_dir_.empty()) {
    std::error_code ec;
    std::filesystem::remove_all(temp_video_dir_, ec);
  }
}

void Routes::attach(std::shared_ptr<Engine> engine) {
  std::unordered_set<std::string> vocab;
  for (auto& w : engine->model().tokenizer.words()) vocab.insert(w);
  auto parser = std::make_shared<const lang::PreferenceParser>(std::move(vocab));
  {
    std::lock_guard<std::mutex> lk(engine_mu_);
    parser_ = std::move(parser);
    engine_ = engine;
  }
  jobs_->attach(std::move(engine));
}

std::shared_ptr<Engine> Routes::engine() const { return model().first; }

std::pair<std::shared_ptr<Engine>, std::shared_ptr<const lang::PreferenceParser>> Routes::model() const {
  std::lock_guard<std::mutex> lk(engine_mu_);
  return {engine_, parser_};
}

void Routes::stop() {
  if (jobs_) jobs_->stop();
  if (render_) render_->stop();
}

const std::vector<Routes::Route>& Routes::table() {
  //                                   method    path                                     public  handler
  static const std::vector<Route> routes = {
      {"GET",    "/",                                        true,  &Routes::get_dashboard},
      {"GET",    "/v1/health",                               true,  &Routes::get_health},
      {"GET",    "/v1/ready",                                true,  &Routes::get_ready},
      {"GET",    "/v1/openapi.yaml",                         true,  &Routes::get_openapi},
      {"GET",    "/v1/model",                                false, &Routes::get_model},
      {"POST",   "/v1/act",                                  false, &Routes::post_act},
      {"POST",   "/v1/act/overlay",                          false, &Routes::post_act_overlay},
      {"POST",   "/act",                                     false, &Routes::post_openvla_act},
      {"GET",    "/metrics",                                 false, &Routes::get_metrics},
      {"POST",   "/v1/evaluations",                          false, &Routes::post_evaluations},
      {"GET",    "/v1/evaluations",                          false, &Routes::get_evaluations},
      {"GET",    "/v1/evaluations/{id}",                     false, &Routes::get_evaluation},
      {"DELETE", "/v1/evaluations/{id}",                     false, &Routes::delete_evaluation},
      {"GET",    "/v1/evaluations/{id}/results.csv",         false, &Routes::get_evaluation_csv},
      {"GET",    "/v1/evaluations/{id}/episodes",            false, &Routes::get_evaluation_episodes},
      {"GET",    "/v1/evaluations/{id}/episodes/{n}/video",  false, &Routes::get_episode_video},
      {"POST",   "/v1/render",                               false, &Routes::post_render},
      {"GET",    "/v1/tasks",                                false, &Routes::get_tasks},
      {"GET",    "/v1/training",                             false, &Routes::get_training},
      {"GET",    "/dashboard/*",                             true,  &Routes::get_dashboard_asset},
  };
  return routes;
}

void Routes::get_health(const httplib::Request&, httplib::Response& res) {
  send_json(res, {{"status", "ok"}});
}

void Routes::get_ready(const httplib::Request&, httplib::Response& res) {
  auto e = engine();
  if (!e || !e->ready()) throw api_error(503, "the model is loading", 1);
  if (draining_) throw api_error(503, "the server is shutting down", 1);
  send_json(res, {{"status", "ready"}});
}

void Routes::get_model(const httplib::Request&, httplib::Response& res) {
  auto e = engine();
  if (!e) throw api_error(503, "the model is loading", 1);
  const auto& m = e->model();
  const auto& c = m.policy.config();
  json cams = json::array();
  for (auto& n : camera_names(c))
    cams.push_back({{"name", n}, {"height", c.image_size}, {"width", c.image_size}, {"channels", 3},
                    {"encodings", {"png", "jpeg", "raw_uint8"}}});
  json words = json::array();
  for (auto& w : lang::PreferenceParser::vocabulary())
    words.push_back({{"word", w.word}, {"canonical", w.canonical}, {"weights", {w.efficiency, 1 - w.efficiency}}});
  json canon = json::array();
  for (auto& w : lang::PreferenceParser::canonical_words())
    canon.push_back({{"word", w.word}, {"weights", {w.efficiency, 1 - w.efficiency}}});
  json meta = json::parse(m.metadata, nullptr, false);
  if (meta.is_discarded()) meta = m.metadata;
  json manifest = json::parse(m.manifest, nullptr, false);  // models/<name>.json beside the checkpoint
  if (!manifest.is_object()) manifest = nullptr;
  json eval = nullptr;
  for (const json& src : {meta, manifest})
    if (src.is_object())
      for (const char* k : {"evaluation", "eval", "evaluation_summary"})
        if (src.contains(k)) eval = src[k];
  json timing = json::array();
  for (auto& [k, ms] : e->timing_table()) timing.push_back({{"k", k}, {"forward_ms", ms}});
  const int N = c.num_visual();
  send_json(res, {
      {"name", m.name}, {"version", m.version}, {"hash", m.hash}, {"path", m.path},
      {"trained", m.trained},
      {"architecture", {{"image_size", c.image_size}, {"patch_size", c.patch_size}, {"d_model", c.d_model},
                        {"num_layers", c.num_layers}, {"num_heads", c.num_heads},
                        {"head", c.head == policy::HeadKind::kFilm ? "film" : "concat"},
                        {"pref_embed", c.pref_embed}, {"head_hidden", {c.head_hidden1, c.head_hidden2}}}},
      {"cameras", cams},
      {"state", {{"dim", c.state_dim}, {"names", {"x", "y", "z", "gripper"}}}},
      {"action", {{"dim", c.action_dim}, {"chunk", c.chunk}, {"low", -1.0}, {"high", 1.0},
                  {"names", {"dx", "dy", "dz", "grip"}}}},
      {"tokens", {{"patch_size", c.patch_size}, {"per_camera", c.patches_per_view()},
                  {"total", N}, {"keep_ratio_min", 1.0 / N}, {"keep_ratio_max", 1.0},
                  {"default_keep_ratio", opt_.default_keep_ratio}}},
      {"instruction", {{"max_tokens", c.max_instr_len}, {"vocabulary_size", m.tokenizer.size()},
                       {"max_bytes", opt_.limits.max_instruction}}},
      {"objectives", lang::objective_names()},
      {"preference_words", canon},
      {"preference_vocabulary", words},
      {"evaluation", eval},
      {"metadata", meta},
      {"manifest", manifest},
      {"forward_ms_by_k", timing},
      {"batching", {{"enabled", e->options().batching}, {"max_batch", e->options().max_batch},
                    {"max_wait_us", e->options().max_wait_us}, {"workers", e->options().workers},
                    {"queue_capacity", e->options().queue_capacity}}},
      {"limits", {{"max_body_bytes", opt_.max_body_bytes}, {"max_image_side", opt_.limits.max_image_side}}},
  });
}

void Routes::act(const httplib::Request& req, httplib::Response& res, ActKind kind) {
  auto t0 = Clock::now();
  const auto m = model();
  const auto& e = m.first;
  const auto& parser = m.second;
  if (!e || !e->ready()) throw api_error(503, "the model is loading", 1);
  if (draining_) throw api_error(503, "the server is shutting down", 1);
  const std::string mt = media_type(req);
  ActRequest r;
  bool double_encoded = false, return_chunk = false;
  InferInput in;
  Resolved resolved;
  {
    Engine::Incoming announce(*e);
    parse_request([&] {
      if (kind == ActKind::kOpenVla) {
        if (mt != "application/json")
          throw api_error(415, "POST /act takes application/json (OpenVLA json-numpy)");
        r = parse_act_openvla(req.body, opt_.limits, &double_encoded, &return_chunk);
      } else if (mt == "application/json") {
        r = parse_act_json(req.body, opt_.limits);
      } else if (mt == "multipart/form-data") {
        std::vector<FormPart> parts;
        for (auto& [name, f] : req.files) parts.push_back({f.name, f.filename, f.content_type, f.content});
        r = parse_act_multipart(parts, opt_.limits);
      } else {
        throw api_error(415, "send application/json or multipart/form-data (got '" +
                                 req.get_header_value("Content-Type").substr(0, 80) + "')");
      }
      in = make_input(r, *e, *parser, opt_.default_keep_ratio, &resolved);
    });
  }
  InferInput overlay_in;
  if (kind == ActKind::kOverlay) overlay_in = in;
  auto t_decoded = Clock::now();
  auto fut = e->submit(std::move(in));
  if (fut.wait_for(std::chrono::seconds(opt_.request_timeout_s)) != std::future_status::ready)
    throw api_error(504, "the model did not answer within " + std::to_string(opt_.request_timeout_s) + " s");
  InferOutput out = fut.get();
  auto t_done = Clock::now();
  Timing t;
  t.decode_ms = ms_between(t0, t_decoded);
  t.total_ms = ms_between(t0, t_done);
  e->record_overhead(t.total_ms - out.forward_ms - out.queue_ms);
  metrics_.stage("decode", t.decode_ms / 1e3);
  metrics_.stage("queue", out.queue_ms / 1e3);
  metrics_.stage("forward", out.forward_ms / 1e3);
  metrics_.stage("total", t.total_ms / 1e3);
  metrics_.kept_tokens(out.k);
  if (!r.request_id.empty()) res.set_header("X-Request-Id", r.request_id);
  if (kind == ActKind::kOverlay) {
    res.set_header("X-Sieve-Kept", std::to_string(out.k) + "/" + std::to_string(resolved.total_tokens));
    res.set_content(overlay_png(overlay_in, out, e->model().policy.config()), "image/png");
    return;
  }
  if (kind == ActKind::kOpenVla) {
    const auto& c = e->model().policy.config();
    json a;
    if (return_chunk) {
      a = json::array();
      for (int h = 0; h < c.chunk; ++h)
        a.push_back(numpy_json(std::vector<float>(out.actions.begin() + h * c.action_dim,
                                                  out.actions.begin() + (h + 1) * c.action_dim),
                               {c.action_dim}));
    } else {
      a = numpy_json(std::vector<float>(out.actions.begin(), out.actions.begin() + c.action_dim),
                     {c.action_dim});
    }
    send_json(res, double_encoded ? json(a.dump()) : a);
    return;
  }
  res.status = 200;
  res.set_content(act_response(r, resolved, out, *e, t), "application/json");
}

void Routes::post_act(const httplib::Request& req, httplib::Response& res) { act(req, res, ActKind::kJson); }

void Routes::post_act_overlay(const httplib::Request& req, httplib::Response& res) {
  act(req, res, ActKind::kOverlay);
}

void Routes::post_openvla_act(const httplib::Request& req, httplib::Response& res) {
  act(req, res, ActKind::kOpenVla);
}

void Routes::get_metrics(const httplib::Request&, httplib::Response& res) {
  res.set_content(metrics_.render(), "text/plain; version=0.0.4; charset=utf-8");
}

void Routes::get_dashboard(const httplib::Request&, httplib::Response& res) {
  std::string html;
  try {
    html = read_file(opt_.dashboard_dir + "/index.html");
  } catch (const std::exception&) {
    throw api_error(404, "no dashboard installed");
  }
  res.set_header("Cache-Control", "no-cache");
  res.set_content(html, "text/html; charset=utf-8");
}

void Routes::get_openapi(const httplib::Request&, httplib::Response& res) {
  std::string text;
  try {
    text = read_file(opt_.openapi_path);
  } catch (const std::exception&) {
    throw api_error(404, "api/openapi.yaml is not installed");
  }
  res.set_content(text, "application/yaml");
}

void Routes::post_evaluations(const httplib::Request& req, httplib::Response& res) {
  if (media_type(req) != "application/json")
    throw api_error(415, "POST /v1/evaluations takes application/json");
  if (draining_) throw api_error(503, "the server is shutting down", 1);
  JobSpec spec;
  parse_request([&] { spec = parse_job_request(req.body); });
  if (spec.policy) {
    // Checked before anything connects: a server that fetched any URL a client names would let
    // its clients reach whatever the server can reach (SSRF).
    if (!policy_host_allowed(spec.policy->url, opt_.allow_policy_hosts)) {
      const auto u = eval::parse_policy_url(spec.policy->url);
      throw api_error(422, "the policy host '" + u.host + ":" + std::to_string(u.port) +
                               "' is not allowed: start the server with --allow-policy-host " + u.host +
                               (opt_.allow_policy_hosts.empty() ? " (no host is allowed by default)" : ""));
    }
  } else if (auto e = engine()) {
    const auto& c = e->model().policy.config();
    if (c.num_views != 2) throw api_error(422, "evaluation needs a policy with front and wrist cameras");
  }
  JobRecord r = jobs_->submit(spec);
  res.set_header("Location", "/v1/evaluations/" + r.id);
  send_json(res, *jobs_->job_json(r.id, true), 202);
}

void Routes::get_evaluations(const httplib::Request&, httplib::Response& res) {
  send_json(res, jobs_->list_json());
}

void Routes::get_evaluation(const httplib::Request& req, httplib::Response& res) {
  auto id = job_id_of(req);
  auto j = jobs_->job_json(id, true);
  if (!j) throw unknown_job(id);
  send_json(res, *j);
}

void Routes::delete_evaluation(const httplib::Request& req, httplib::Response& res) {
  auto id = job_id_of(req);
  if (!jobs_->cancel(id)) throw unknown_job(id);
  send_json(res, *jobs_->job_json(id, true));
}

void Routes::get_evaluation_csv(const httplib::Request& req, httplib::Response& res) {
  auto id = job_id_of(req);
  auto csv = jobs_->results_csv(id);
  if (!csv) throw unknown_job(id);
  res.set_header("Content-Disposition", "attachment; filename=\"" + id + ".csv\"");
  res.set_content(*csv, "text/csv; charset=utf-8");
}

void Routes::get_evaluation_episodes(const httplib::Request& req, httplib::Response& res) {
  auto id = job_id_of(req);
  auto j = jobs_->episodes_json(id);
  if (!j) throw unknown_job(id);
  send_json(res, *j);
}

void Routes::get_episode_video(const httplib::Request& req, httplib::Response& res) {
  auto id = job_id_of(req);
  const std::string ns = path_segments(req.path).at(4);
  if (ns.empty() || ns.size() > 9 || ns.find_first_not_of("0123456789") != std::string::npos)
    throw api_error(404, "episode '" + ns.substr(0, 20) + "' is not an episode number");
  if (!jobs_->store().get(id)) throw unknown_job(id);
  std::string path = jobs_->video_path(id, std::stoll(ns));
  std::string data;
  try {
    if (path.empty()) throw std::runtime_error("none");
    data = read_file(path);
  } catch (const std::exception&) {
    throw api_error(404, "episode " + ns + " of " + id + " has no video");
  }
  // httplib answers satisfiable Range requests; one that starts past the end gets the
  // error shape and the "bytes */size" Content-Range that RFC 9110 asks for.
  for (const auto& [first, last] : req.ranges)
    if (first >= static_cast<ssize_t>(data.size()) || (first < 0 && last == 0)) {
      res.set_header("Content-Range", "bytes */" + std::to_string(data.size()));
      throw api_error(416, "the requested range starts past the end of the video (" + std::to_string(data.size()) +
                               " bytes)");
    }
  res.set_header("Cache-Control", "max-age=3600");
  res.set_content(data, "video/webm");  // httplib sets Content-Length (and answers Range requests)
}

void Routes::post_render(const httplib::Request& req, httplib::Response& res) {
  if (media_type(req) != "application/json") throw api_error(415, "POST /v1/render takes application/json");
  auto e = engine();
  if (!e) throw api_error(503, "the model is loading", 1);
  json j;
  try {
    j = json::parse(req.body);
  } catch (const json::exception& ex) {
    throw api_error(400, std::string("malformed JSON: ") + ex.what());
  }
  if (!j.is_object()) throw api_error(400, "the body must be a JSON object");
  for (auto& [k, v] : j.items())
    if (k != "task" && k != "seed" && k != "perturbation") throw api_error(400, "unknown field '" + k + "'");
  if (!j.contains("task") || !j["task"].is_string()) throw api_error(400, "'task' (a task name) is required");
  uint64_t seed = 0;
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned()) throw api_error(400, "'seed' must be a non-negative integer");
    seed = j["seed"].get<uint64_t>();
  }
  std::string pert = "none";
  if (j.contains("perturbation")) {
    if (!j["perturbation"].is_string()) throw api_error(400, "'perturbation' must be a string such as \"light:3\"");
    pert = j["perturbation"].get<std::string>();
    std::replace(pert.begin(), pert.end(), '+', ',');
  }
  const std::string task = j["task"].get<std::string>();
  const auto& names = sim::all_task_names();
  if (std::find(names.begin(), names.end(), task) == names.end())
    throw api_error(422, "unknown task '" + task.substr(0, 60) + "' (GET /v1/tasks lists them)");
  try {
    sim::Perturbation::parse(pert);
  } catch (const std::invalid_argument& ex) {
    throw api_error(422, ex.what());
  }
  auto fut = render_->submit(task, seed, pert, e->model().policy.config().image_size);
  if (fut.wait_for(std::chrono::seconds(opt_.request_timeout_s)) != std::future_status::ready)
    throw api_error(504, "the render did not finish within " + std::to_string(opt_.request_timeout_s) + " s");
  RenderResult r;
  try {
    r = fut.get();
  } catch (const std::invalid_argument& ex) {
    throw api_error(422, ex.what());
  }
  send_json(res, {{"task", r.task},
                  {"seed", r.seed},
                  {"perturbation", r.perturbation},
                  {"instruction", r.instruction},
                  {"state", r.state},
                  {"size", r.size},
                  {"images", {{"front", base64_encode(r.front_png)}, {"wrist", base64_encode(r.wrist_png)}}}});
}

void Routes::get_tasks(const httplib::Request&, httplib::Response& res) {
  json suites = json::object(), tasks = json::array();
  for (const auto& suite : sim::suite_names()) {
    suites[suite] = sim::task_names(suite);
    for (const auto& t : sim::task_names(suite)) {
      auto task = sim::make_task(t);
      tasks.push_back({{"name", t}, {"suite", suite}, {"instruction", task->instructions().at(0)},
                       {"horizon", task->horizon()}});
    }
  }
  send_json(res, {{"suites", suites},
                  {"tasks", tasks},
                  {"perturbations", sim::perturb_kind_names()},
                  {"severities", {1, 2, 3, 4, 5}}});
}

void Routes::get_training(const httplib::Request&, httplib::Response& res) {
  namespace fs = std::filesystem;
  auto e = engine();
  if (!e) throw api_error(503, "the model is loading", 1);
  const auto& m = e->model();
  // The run: --runs-dir, else the manifest's "run_dir" (models/<name>.json beside the
  // checkpoint, or the checkpoint's own metadata), else the checkpoint's folder.
  std::string run = opt_.runs_dir, stage;
  json manifest = json::parse(m.manifest, nullptr, false);
  if (!m.path.empty()) {
    fs::path ck(m.path);
    if (run.empty() && manifest.is_object() && manifest.contains("run_dir") && manifest["run_dir"].is_string()) {
      fs::path rd(manifest["run_dir"].get<std::string>());
      run = rd.is_absolute() ? rd.string() : sieve_path(rd.string());
    }
    if (run.empty()) run = ck.parent_path().empty() ? std::string(".") : ck.parent_path().string();
  }
  if (run.empty()) throw api_error(404, "no training run: the policy was not loaded from a checkpoint (use --runs-dir)");
  if (manifest.is_object() && manifest.contains("stage") && manifest["stage"].is_string())
    stage = manifest["stage"].get<std::string>();
  try {
    json cfg = json::parse(read_file(run + "/config.json"), nullptr, false);
    if (cfg.is_object() && cfg.contains("stage") && cfg["stage"].is_string()) stage = cfg["stage"].get<std::string>();
  } catch (const std::exception&) {
  }
  std::ifstream in(run + "/metrics.jsonl");
  if (!in)
    throw api_error(404, "no training logs (metrics.jsonl) for this checkpoint: start the server with --runs-dir "
                         "RUN, the folder a `sieve train` run wrote");
  std::vector<json> rows;
  std::string line;
  size_t skipped = 0;
  while (std::getline(in, line)) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    json row = json::parse(line, nullptr, false);
    if (row.is_object()) rows.push_back(std::move(row));
    else ++skipped;
  }
  // Long runs are thinned to at most kMax points (every stride-th row, the last kept).
  constexpr size_t kMax = 5000;
  size_t stride = rows.size() > kMax ? (rows.size() + kMax - 1) / kMax : 1;
  json metrics = json::array();
  for (size_t i = 0; i < rows.size(); ++i)
    if (i % stride == 0 || i + 1 == rows.size()) metrics.push_back(std::move(rows[i]));
  send_json(res, {{"run", run},
                  {"stage", stage.empty() ? json(nullptr) : json(stage)},
                  {"rows", rows.size()},
                  {"stride", stride},
                  {"skipped_lines", skipped},
                  {"metrics", metrics}});
}

void Routes::get_dashboard_asset(const httplib::Request& req, httplib::Response& res) {
  namespace fs = std::filesystem;
  const std::string rel = req.path.substr(std::string("/dashboard/").size());
  // Only plain names below the dashboard folder: no "..", no hidden files, no backslashes.
  for (const auto& seg : path_segments(rel))
    if (seg == ".." || seg.front() == '.' || seg.find('\\') != std::string::npos ||
        seg.find('\0') != std::string::npos)
      throw api_error(404, "no dashboard file " + req.path.substr(0, 200));
  std::error_code ec;
  fs::path root = fs::weakly_canonical(opt_.dashboard_dir, ec);
  fs::path file = fs::weakly_canonical(fs::path(opt_.dashboard_dir) / rel, ec);
  const std::string r = root.string() + "/";
  if (ec || file.string().compare(0, r.size(), r) != 0 || !fs::is_regular_file(file, ec))
    throw api_error(404, "no dashboard file " + req.path.substr(0, 200));
  static const std::vector<std::pair<std::string, std::string>> types = {
      {".html", "text/html; charset=utf-8"}, {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"}, {".css", "text/css; charset=utf-8"},
      {".svg", "image/svg+xml"}, {".png", "image/png"}, {".json", "application/json"},
      {".ico", "image/x-icon"}, {".txt", "text/plain; charset=utf-8"}, {".webm", "video/webm"}};
  std::string ext = file.extension().string(), type = "application/octet-stream";
  for (auto& [x, t] : types)
    if (x == ext) type = t;
  std::string data;
  try {
    data = read_file(file.string());
  } catch (const std::exception&) {
    throw api_error(404, "no dashboard file " + req.path.substr(0, 200));
  }
  res.set_header("Cache-Control", "no-cache");
  res.set_content(data, type);
}

}  // namespace sieve::server
