// HTTP layer: route table, middleware (CORS, API key, readiness), the handler wrapper, and
// the route handlers. See server.h.
#include "server/server.h"

#include <httplib.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>
#include <unordered_set>

#include <sys/socket.h>

#include <cerrno>
#include <cstring>

#include "common/files.h"
#include "common/paths.h"
#include "server/api_error.h"
#include "server/eval_jobs.h"
#include "server/image_codec.h"
#include "server/render_service.h"
#include "sim/perturb.h"
#include "sim/task.h"

namespace sieve::server {
namespace {
constexpr int kListenBacklog = 1024;  // connections waiting to be accepted (the kernel caps it at somaxconn)

using nlohmann::json;
using Clock = std::chrono::steady_clock;

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

void send_error(httplib::Response& res, int status, const std::string& type, const std::string& msg,
                int retry_after = 0) {
  res.status = status;
  json body = {{"error", {{"code", status}, {"type", type}, {"message", msg}}}};
  res.set_content(body.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
  if (retry_after > 0) res.set_header("Retry-After", std::to_string(retry_after));
}

void send_json(httplib::Response& res, const json& j, int status = 200) {
  res.status = status;
  res.set_content(j.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

std::string media_type(const httplib::Request& req) {
  std::string ct = req.get_header_value("Content-Type");
  size_t semi = ct.find(';');
  if (semi != std::string::npos) ct = ct.substr(0, semi);
  while (!ct.empty() && ct.back() == ' ') ct.pop_back();
  for (auto& c : ct) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ct;
}

// "/v1/evaluations/e-1/episodes" -> {"v1", "evaluations", "e-1", "episodes"}.
std::vector<std::string> path_segments(const std::string& path) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i < path.size()) {
    size_t j = path.find('/', i);
    if (j == std::string::npos) j = path.size();
    if (j > i) out.push_back(path.substr(i, j - i));
    i = j + 1;
  }
  return out;
}

// A route pattern matches segment by segment: "{name}" matches one non-empty segment, a
// final "*" one or more segments.
bool path_matches(const std::string& pattern, const std::string& path) {
  if (pattern.find('{') == std::string::npos && pattern.find('*') == std::string::npos) return pattern == path;
  if (path.find("//") != std::string::npos || (path.size() > 1 && path.back() == '/')) return false;
  auto p = path_segments(pattern), q = path_segments(path);
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i] == "*" && i + 1 == p.size()) return q.size() > i;
    if (i >= q.size()) return false;
    if (p[i].front() == '{') continue;
    if (p[i] != q[i]) return false;
  }
  return p.size() == q.size();
}

}  // namespace

std::vector<std::string> read_api_keys(const std::string& path) {
  std::string text = read_file(path);
  std::vector<std::string> keys;
  size_t i = 0;
  while (i <= text.size()) {
    size_t j = text.find('\n', i);
    if (j == std::string::npos) j = text.size();
    std::string line = text.substr(i, j - i);
    size_t a = line.find_first_not_of(" \t\r");
    size_t b = line.find_last_not_of(" \t\r");
    if (a != std::string::npos && line[a] != '#') keys.push_back(line.substr(a, b - a + 1));
    i = j + 1;
  }
  if (keys.empty()) throw std::runtime_error(path + ": no API key in the file");
  return keys;
}

bool key_matches(const std::string& given, const std::vector<std::string>& keys) {
  bool any = false;
  for (const auto& k : keys) {
    // Fold every byte of the stored key (and the length difference) into one accumulator.
    unsigned diff = static_cast<unsigned>(given.size() ^ k.size());
    for (size_t i = 0; i < k.size(); ++i) {
      unsigned char g = i < given.size() ? static_cast<unsigned char>(given[i]) : 0;
      diff |= g ^ static_cast<unsigned char>(k[i]);
    }
    any |= (diff == 0);
  }
  return any;
}

// Everything that touches httplib.
struct Server::Impl {
  httplib::Server srv;
  int listen_fd = -1;  // the listening socket, seen through set_socket_options
  using Handler = std::function<void(const httplib::Request&, httplib::Response&)>;
  struct Route {
    std::string method, path;
    bool is_public;
    Handler fn;
  };
  std::vector<Route> routes;
};

Server::Server(ServerOptions opt) : impl_(std::make_unique<Impl>()), opt_(std::move(opt)) {
  if (opt_.dashboard_dir.empty()) opt_.dashboard_dir = sieve_path("dashboard");
  if (opt_.openapi_path.empty()) opt_.openapi_path = sieve_path("api/openapi.yaml");
  // Image decoding runs on HTTP threads; OpenCV's own thread pool would oversubscribe the cores.
  cv::setNumThreads(0);
  auto& srv = impl_->srv;
  const int threads = std::max(4, opt_.http_threads);
  srv.new_task_queue = [threads] { return new httplib::ThreadPool(static_cast<size_t>(threads)); };
  srv.set_payload_max_length(opt_.max_body_bytes);
  srv.set_read_timeout(opt_.read_timeout_s, 0);
  srv.set_write_timeout(opt_.write_timeout_s, 0);
  srv.set_keep_alive_max_count(1000);
  // Without TCP_NODELAY, a response written in two segments waits for the client's delayed
  // ACK (~40 ms on Linux): measured as a constant ~90 ms on every act request.
  srv.set_tcp_nodelay(true);
  srv.set_keep_alive_timeout(5);
  // Debian's libcpp-httplib listens with a backlog of 5, compiled into the library. 64 clients
  // connecting at once overflowed it (nstat: TcpExtListenOverflows), the kernel dropped their
  // handshakes, and some first requests failed after the 1 s SYN retransmit. bind() below
  // listens again on the same socket with a deeper queue; this keeps the default options.
  // httplib's default options set SO_REUSEPORT, with which a second server binds the same
  // port and the kernel splits the clients between the two. SO_REUSEADDR alone allows a
  // restart while old connections linger in TIME_WAIT and refuses a second listener.
  srv.set_socket_options([impl = impl_.get()](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    impl->listen_fd = sock;
  });

  metrics_.gauge("sieve_model_ready", "1 once the model is loaded and warmed up.", [this] {
    auto e = engine();
    return e && e->ready() ? 1.0 : 0.0;
  });
  metrics_.gauge("sieve_queue_depth", "Act requests waiting for an inference worker.", [this] {
    auto e = engine();
    return e ? static_cast<double>(e->queue_depth()) : 0.0;
  });
  metrics_.gauge("sieve_busy_workers", "Inference workers running a batch now.", [this] {
    auto e = engine();
    return e ? static_cast<double>(e->busy_workers()) : 0.0;
  });

  // ---- handlers (named <verb>_<resource>) ----
  auto get_health = [](const httplib::Request&, httplib::Response& res) {
    send_json(res, {{"status", "ok"}});
  };
  auto get_ready = [this](const httplib::Request&, httplib::Response& res) {
    auto e = engine();
    if (!e || !e->ready()) throw api_error(503, "the model is loading", 1);
    if (draining_) throw api_error(503, "the server is shutting down", 1);
    send_json(res, {{"status", "ready"}});
  };
  auto get_model = [this](const httplib::Request&, httplib::Response& res) {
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
  };

  // Shared by the three act routes: parse -> validate -> submit -> wait.
  enum class ActKind { kJson, kOverlay, kOpenVla };
  auto act = [this](const httplib::Request& req, httplib::Response& res, ActKind kind) {
    auto t0 = Clock::now();
    auto e = engine();
    if (!e || !e->ready()) throw api_error(503, "the model is loading", 1);
    if (draining_) throw api_error(503, "the server is shutting down", 1);
    const std::string mt = media_type(req);
    ActRequest r;
    bool double_encoded = false, return_chunk = false;
    InferInput in;
    Resolved resolved;
    {
      Engine::Incoming announce(*e);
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
      in = make_input(r, *e, *parser_, opt_.default_keep_ratio, &resolved);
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
  };
  auto post_act = [act](const httplib::Request& q, httplib::Response& s) { act(q, s, ActKind::kJson); };
  auto post_act_overlay = [act](const httplib::Request& q, httplib::Response& s) { act(q, s, ActKind::kOverlay); };
  auto post_openvla_act = [act](const httplib::Request& q, httplib::Response& s) { act(q, s, ActKind::kOpenVla); };

  auto get_metrics = [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics_.render(), "text/plain; version=0.0.4; charset=utf-8");
  };
  auto get_dashboard = [this](const httplib::Request&, httplib::Response& res) {
    std::string html;
    try {
      html = read_file(opt_.dashboard_dir + "/index.html");
    } catch (const std::exception&) {
      throw api_error(404, "no dashboard installed");
    }
    res.set_header("Cache-Control", "no-cache");
    res.set_content(html, "text/html; charset=utf-8");
  };
  auto get_openapi = [this](const httplib::Request&, httplib::Response& res) {
    std::string text;
    try {
      text = read_file(opt_.openapi_path);
    } catch (const std::exception&) {
      throw api_error(404, "api/openapi.yaml is not installed");
    }
    res.set_content(text, "application/yaml");
  };

  // ---- evaluation jobs, renders, tasks, training curves, dashboard assets ----
  // (issue 6; the job runner and store live in eval_jobs.h / job_store.h)
  {
    std::string video_dir;
    std::string db_path;
    if (!opt_.data_dir.empty()) {
      make_dirs(opt_.data_dir);
      db_path = opt_.data_dir + "/jobs.sqlite";
      video_dir = opt_.data_dir + "/videos";
    } else {
      // No data dir: jobs live in an in-memory database, videos in a temporary folder.
      std::string tmpl = (std::getenv("TMPDIR") ? std::string(std::getenv("TMPDIR")) : std::string("/tmp")) +
                         "/sieve-videos-XXXXXX";
      std::vector<char> buf(tmpl.begin(), tmpl.end());
      buf.push_back('\0');
      if (::mkdtemp(buf.data())) temp_video_dir_ = video_dir = buf.data();
    }
    RunnerOptions ro;
    ro.workers = opt_.eval_workers;
    ro.max_queued = opt_.eval_queue;
    ro.nice = opt_.eval_nice;
    ro.video_dir = video_dir;
    jobs_ = std::make_unique<JobRunner>(std::shared_ptr<JobStore>(open_sqlite_store(db_path)), ro);
    render_ = std::make_unique<RenderService>();
  }
  auto job_id_of = [](const httplib::Request& req) { return path_segments(req.path).at(2); };
  auto unknown_job = [](const std::string& id) {
    std::string shown = id.substr(0, 64);  // control bytes (a %00 in the path) would cut the message
    for (auto& c : shown)
      if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
    return api_error(404, "no evaluation job '" + shown + "'");
  };
  auto post_evaluations = [this](const httplib::Request& req, httplib::Response& res) {
    if (media_type(req) != "application/json")
      throw api_error(415, "POST /v1/evaluations takes application/json");
    if (draining_) throw api_error(503, "the server is shutting down", 1);
    JobSpec spec = parse_job_request(req.body);
    auto e = engine();
    if (e) {
      const auto& c = e->model().policy.config();
      if (c.num_views != 2) throw api_error(422, "evaluation needs a policy with front and wrist cameras");
    }
    JobRecord r = jobs_->submit(spec);
    res.set_header("Location", "/v1/evaluations/" + r.id);
    send_json(res, *jobs_->job_json(r.id, true), 202);
  };
  auto get_evaluations = [this](const httplib::Request&, httplib::Response& res) {
    send_json(res, jobs_->list_json());
  };
  auto get_evaluation = [this, job_id_of, unknown_job](const httplib::Request& req, httplib::Response& res) {
    auto id = job_id_of(req);
    auto j = jobs_->job_json(id, true);
    if (!j) throw unknown_job(id);
    send_json(res, *j);
  };
  auto delete_evaluation = [this, job_id_of, unknown_job](const httplib::Request& req, httplib::Response& res) {
    auto id = job_id_of(req);
    if (!jobs_->cancel(id)) throw unknown_job(id);
    send_json(res, *jobs_->job_json(id, true));
  };
  auto get_evaluation_csv = [this, job_id_of, unknown_job](const httplib::Request& req, httplib::Response& res) {
    auto id = job_id_of(req);
    auto csv = jobs_->results_csv(id);
    if (!csv) throw unknown_job(id);
    res.set_header("Content-Disposition", "attachment; filename=\"" + id + ".csv\"");
    res.set_content(*csv, "text/csv; charset=utf-8");
  };
  auto get_evaluation_episodes = [this, job_id_of, unknown_job](const httplib::Request& req, httplib::Response& res) {
    auto id = job_id_of(req);
    auto j = jobs_->episodes_json(id);
    if (!j) throw unknown_job(id);
    send_json(res, *j);
  };
  auto get_episode_video = [this, job_id_of, unknown_job](const httplib::Request& req, httplib::Response& res) {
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
  };

  auto post_render = [this](const httplib::Request& req, httplib::Response& res) {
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
  };

  auto get_tasks = [](const httplib::Request&, httplib::Response& res) {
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
  };

  auto get_training = [this](const httplib::Request&, httplib::Response& res) {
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
    if (!in) throw api_error(404, "no training logs (metrics.jsonl) in " + run);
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
  };

  auto get_dashboard_asset = [this](const httplib::Request& req, httplib::Response& res) {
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
  };

  // ---- the route table ----
  //                 method   path                 public  handler
  impl_->routes = {
      {"GET",  "/",                    true,  get_dashboard},
      {"GET",  "/v1/health",           true,  get_health},
      {"GET",  "/v1/ready",            true,  get_ready},
      {"GET",  "/v1/openapi.yaml",     true,  get_openapi},
      {"GET",  "/v1/model",            false, get_model},
      {"POST", "/v1/act",              false, post_act},
      {"POST", "/v1/act/overlay",      false, post_act_overlay},
      {"POST", "/act",                 false, post_openvla_act},
      {"GET",  "/metrics",             false, get_metrics},
      // evaluation jobs (issue 6)
      {"POST",   "/v1/evaluations",                          false, post_evaluations},
      {"GET",    "/v1/evaluations",                          false, get_evaluations},
      {"GET",    "/v1/evaluations/{id}",                     false, get_evaluation},
      {"DELETE", "/v1/evaluations/{id}",                     false, delete_evaluation},
      {"GET",    "/v1/evaluations/{id}/results.csv",         false, get_evaluation_csv},
      {"GET",    "/v1/evaluations/{id}/episodes",            false, get_evaluation_episodes},
      {"GET",    "/v1/evaluations/{id}/episodes/{n}/video",  false, get_episode_video},
      {"POST",   "/v1/render",                               false, post_render},
      {"GET",    "/v1/tasks",                                false, get_tasks},
      {"GET",    "/v1/training",                             false, get_training},
      {"GET",    "/dashboard/*",                             true,  get_dashboard_asset},
  };

  // One dispatcher for every method and path: routing, CORS, auth, the wrapper, metrics.
  auto dispatch = [this](const httplib::Request& req, httplib::Response& res) {
    auto t0 = Clock::now();
    std::string route = "unmatched";
    // CORS: echo an allowed Origin.
    const std::string origin = req.get_header_value("Origin");
    bool cors_ok = false;
    if (!origin.empty())
      for (auto& o : opt_.cors_origins)
        if (o == "*" || o == origin) cors_ok = true;
    if (cors_ok) {
      res.set_header("Access-Control-Allow-Origin", origin);
      res.set_header("Vary", "Origin");
      res.set_header("Access-Control-Expose-Headers", "X-Request-Id, X-Sieve-Kept, Retry-After");
    }
    try {
      const Impl::Route* match = nullptr;
      std::string allow;
      for (auto& r : impl_->routes)
        if (path_matches(r.path, req.path)) {
          allow += (allow.empty() ? "" : ", ") + r.method;
          if (r.method == req.method || (req.method == "HEAD" && r.method == "GET")) match = &r;
          route = r.path;  // the pattern: one metrics label per route, not per job id
        }
      if (req.method == "OPTIONS" && !allow.empty()) {
        res.status = 204;
        res.set_header("Allow", allow + ", OPTIONS");
        if (cors_ok) {
          res.set_header("Access-Control-Allow-Methods", allow + ", OPTIONS");
          res.set_header("Access-Control-Allow-Headers", "Authorization, Content-Type, X-Api-Key");
          res.set_header("Access-Control-Max-Age", "600");
        }
      } else if (allow.empty()) {
        throw api_error(404, "no route " + req.path.substr(0, 200));
      } else if (!match) {
        res.set_header("Allow", allow);
        throw api_error(405, req.method + " is not allowed on " + req.path + " (allowed: " + allow + ")");
      } else {
        if (!match->is_public && !opt_.api_keys.empty()) {
          std::string key = req.get_header_value("X-Api-Key");
          std::string auth = req.get_header_value("Authorization");
          if (key.empty() && auth.rfind("Bearer ", 0) == 0) key = auth.substr(7);
          if (key.empty() || !key_matches(key, opt_.api_keys)) {
            metrics_.event("auth_failures");
            res.set_header("WWW-Authenticate", "Bearer");
            throw api_error(401, key.empty() ? "an API key is required (Authorization: Bearer <key> or X-Api-Key)"
                                             : "invalid API key");
          }
        }
        match->fn(req, res);
      }
    } catch (const ApiError& e) {
      send_error(res, e.status, e.type, e.what(), e.retry_after_s);
    } catch (const json::exception& e) {
      send_error(res, 400, "invalid_request_error", std::string("bad JSON value: ") + e.what());
    } catch (const std::invalid_argument& e) {
      send_error(res, 400, "invalid_request_error", e.what());
    } catch (const std::exception& e) {
      send_error(res, 500, "server_error", e.what());
    } catch (...) {
      send_error(res, 500, "server_error", "unknown error");
    }
    double secs = ms_between(t0, Clock::now()) / 1e3;
    // httplib's "unset" (set_content leaves it); httplib itself would answer a Range with 206
    if (res.status == -1) res.status = req.ranges.empty() ? 200 : 206;
    // httplib 0.11 applies a request's Range to error bodies too (cutting the JSON and adding
    // a Content-Range for it). The Request is httplib's own, non-const object.
    if (res.status >= 400) const_cast<httplib::Request&>(req).ranges.clear();
    metrics_.request(route, req.method, res.status, secs);
    if (opt_.access_log && route != "/v1/health" && route != "/v1/ready" && route != "/metrics")
      std::fprintf(stderr, "%s\n",
                   json{{"method", req.method}, {"path", req.path.substr(0, 200)}, {"status", res.status},
                        {"ms", secs * 1e3}, {"remote", req.remote_addr}}
                       .dump(-1, ' ', false, json::error_handler_t::replace)
                       .c_str());
  };
  srv.Get(".*", dispatch);
  srv.Post(".*", dispatch);
  srv.Put(".*", dispatch);
  srv.Patch(".*", dispatch);
  srv.Delete(".*", dispatch);
  srv.Options(".*", dispatch);

  // 411 before any body is read, for the two requests whose length httplib cannot bound or
  // would answer with a bare 400: a chunked body (0.11 applies the body limit only to bodies
  // with a Content-Length and reads a chunked one whole), and a body-carrying method with
  // neither header (`curl -X POST URL` without -d).
  srv.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    auto te = req.get_header_value("Transfer-Encoding");
    std::transform(te.begin(), te.end(), te.begin(), [](unsigned char c) { return std::tolower(c); });
    const bool chunked = te.find("chunked") != std::string::npos;
    const bool with_body = req.method == "POST" || req.method == "PUT" || req.method == "PATCH";
    if (!chunked && !(with_body && te.empty() && !req.has_header("Content-Length")))
      return httplib::Server::HandlerResponse::Unhandled;
    send_error(res, 411, "invalid_request_error",
               chunked ? "chunked request bodies are not accepted: send the body with a Content-Length (at most " +
                             std::to_string(opt_.max_body_bytes) + " bytes)"
                       : req.method + " " + req.path.substr(0, 200) +
                             " has no body: send one with a Content-Length header (curl -d or --data-binary)");
    if (chunked) res.set_header("Connection", "close");  // the unread body must not be parsed as a request
    metrics_.request("unmatched", req.method, 411, 0);
    return httplib::Server::HandlerResponse::Handled;
  });

  // Errors httplib answers itself (413, 400 on a broken request line or multipart body, ...):
  // give them the JSON shape too. Our own error bodies are left alone.
  srv.set_error_handler(httplib::Server::HandlerWithResponse(
      [this](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
    // httplib answers a method none of the handlers above is registered for (TRACE, CONNECT,
    // an unknown word) with 400; the request was readable, its method is not implemented.
    static const std::set<std::string> dispatched = {"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"};
    if (res.status == 400 && !req.method.empty() && !dispatched.count(req.method)) {
      std::string m = req.method.substr(0, 32);
      for (char& c : m)
        if (c < 0x21 || c > 0x7e) c = '?';
      send_error(res, 501, "not_implemented_error",
                 "method " + m + " is not implemented; this server answers GET, HEAD, POST, DELETE and OPTIONS");
      metrics_.request("unmatched", "OTHER", 501, 0);
      return httplib::Server::HandlerResponse::Handled;
    }
    std::string msg = res.status == 413 ? "the request body is larger than the limit of " +
                                              std::to_string(opt_.max_body_bytes) + " bytes"
                      : res.status == 404 ? "no route " + req.path.substr(0, 200)
                                          : "the request could not be read (HTTP " + std::to_string(res.status) + ")";
    send_error(res, res.status, error_type_for(res.status), msg);
    metrics_.request("unmatched", req.method.empty() ? "UNKNOWN" : req.method, res.status, 0);
    return httplib::Server::HandlerResponse::Handled;
  }));
  srv.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
    send_error(res, 500, "server_error", "internal error");
  });
}

Server::~Server() {
  stop();
  jobs_.reset();
  render_.reset();
  if (!temp_video_dir_.empty()) {
    std::error_code ec;
    std::filesystem::remove_all(temp_video_dir_, ec);
  }
}

bool Server::bind(std::string* err) {
  auto& srv = impl_->srv;
  if (opt_.port == 0) {
    port_ = srv.bind_to_any_port(opt_.host);
    if (port_ <= 0) {
      if (err) *err = "cannot bind " + opt_.host + " to any port";
      return false;
    }
  } else {
    if (!srv.bind_to_port(opt_.host, opt_.port)) {
      if (err) *err = "cannot bind " + opt_.host + ":" + std::to_string(opt_.port) + " (in use, or a bad address)";
      return false;
    }
    port_ = opt_.port;
  }
  if (impl_->listen_fd >= 0 && ::listen(impl_->listen_fd, kListenBacklog) != 0)
    std::fprintf(stderr, "sieve serve: could not deepen the listen queue to %d (%s); keeping 5\n", kListenBacklog,
                 std::strerror(errno));
  return true;
}

void Server::run() {
  run_started_ = true;
  if (stopping_) return;  // stopped before it began: see stop()
  impl_->srv.listen_after_bind();
}

void Server::attach(std::shared_ptr<Engine> engine) {
  std::unordered_set<std::string> vocab;
  for (auto& w : engine->model().tokenizer.words()) vocab.insert(w);
  auto parser = std::make_unique<lang::PreferenceParser>(std::move(vocab));
  std::lock_guard<std::mutex> lk(engine_mu_);
  parser_ = std::move(parser);
  engine_ = engine;
  if (jobs_) jobs_->attach(std::move(engine));
}

std::shared_ptr<Engine> Server::engine() const {
  std::lock_guard<std::mutex> lk(engine_mu_);
  return engine_;
}

void Server::stop() {
  // httplib's stop() does nothing until its listen loop runs, so a stop that comes right
  // after run() began (a model that fails to load at start-up) would leave run() serving
  // for ever. Either run() sees stopping_ and never listens, or this sees run_started_ and
  // waits for the loop before stopping it.
  stopping_ = true;
  if (impl_ && run_started_)
    for (int i = 0; i < 500 && !impl_->srv.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (impl_) impl_->srv.stop();
  if (jobs_) jobs_->stop();
  if (render_) render_->stop();
}

}  // namespace sieve::server
