// HTTP layer: route table, middleware (CORS, API key, readiness), the handler wrapper, and
// the route handlers. See server.h.
#include "server/server.h"

#include <httplib.h>

#include <opencv2/core.hpp>

#include <chrono>
#include <cstdio>
#include <functional>
#include <nlohmann/json.hpp>
#include <unordered_set>

#include "common/files.h"
#include "common/paths.h"
#include "server/api_error.h"

namespace sieve::server {
namespace {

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
    json eval = nullptr;
    if (meta.is_object()) {
      for (const char* k : {"evaluation", "eval", "evaluation_summary"})
        if (meta.contains(k)) eval = meta[k];
    }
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
    send_json(res, act_response(r, resolved, out, *e, t));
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
        if (r.path == req.path) {
          allow += (allow.empty() ? "" : ", ") + r.method;
          if (r.method == req.method || (req.method == "HEAD" && r.method == "GET")) match = &r;
        }
      if (!allow.empty()) route = req.path;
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
    if (res.status == -1) res.status = 200;  // httplib's "unset" (set_content leaves it)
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

  // Errors httplib answers itself (413, 400 on a broken request line or multipart body, ...):
  // give them the JSON shape too. Our own error bodies are left alone.
  srv.set_error_handler(httplib::Server::HandlerWithResponse(
      [this](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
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

Server::~Server() { stop(); }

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
  return true;
}

void Server::run() { impl_->srv.listen_after_bind(); }

void Server::attach(std::shared_ptr<Engine> engine) {
  std::unordered_set<std::string> vocab;
  for (auto& w : engine->model().tokenizer.words()) vocab.insert(w);
  auto parser = std::make_unique<lang::PreferenceParser>(std::move(vocab));
  std::lock_guard<std::mutex> lk(engine_mu_);
  parser_ = std::move(parser);
  engine_ = std::move(engine);
}

std::shared_ptr<Engine> Server::engine() const {
  std::lock_guard<std::mutex> lk(engine_mu_);
  return engine_;
}

void Server::stop() {
  if (impl_) impl_->srv.stop();
}

}  // namespace sieve::server
