// The HTTP transport: binding and listening, one dispatcher for every method and path
// (routing over Routes::table(), CORS, API keys, the error shape, metrics, the access log),
// and the answers httplib gives itself. The handlers are in routes.cc. See server.h.
#include "server/server.h"

#include <httplib.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include <sys/socket.h>

#include "common/paths.h"
#include "server/api_error.h"
#include "server/http.h"
#include "server/routes.h"

namespace sieve::server {
namespace {
constexpr int kListenBacklog = 1024;  // connections waiting to be accepted (the kernel caps it at somaxconn)

using nlohmann::json;

}  // namespace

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

  routes_ = std::make_unique<Routes>(opt_, metrics_, draining_);

  auto dispatch = [this](const httplib::Request& q, httplib::Response& s) { this->dispatch(q, s); };
  srv.Get(".*", dispatch);
  srv.Post(".*", dispatch);
  srv.Put(".*", dispatch);
  srv.Patch(".*", dispatch);
  srv.Delete(".*", dispatch);
  srv.Options(".*", dispatch);
  using Answer = httplib::Server::HandlerResponse;
  srv.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    return refuse_unbounded_body(req, res) ? Answer::Handled : Answer::Unhandled;
  });
  srv.set_error_handler(
      httplib::Server::HandlerWithResponse([this](const httplib::Request& req, httplib::Response& res) {
        return shape_httplib_error(req, res) ? Answer::Handled : Answer::Unhandled;
      }));
  srv.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
    send_error(res, 500, "server_error", "internal error");
  });
}

// One dispatcher for every method and path: routing, CORS, auth, the wrapper, metrics.
void Server::dispatch(const httplib::Request& req, httplib::Response& res) {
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
    const Routes::Route* match = nullptr;
    std::string allow;
    for (auto& r : Routes::table())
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
      (routes_.get()->*match->fn)(req, res);
    }
  } catch (...) {
    send_exception(req, res, route, std::current_exception());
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
}

// 411 before any body is read, for the two requests whose length httplib cannot bound or
// would answer with a bare 400: a chunked body (0.11 applies the body limit only to bodies
// with a Content-Length and reads a chunked one whole), and a body-carrying method with
// neither header (`curl -X POST URL` without -d).
bool Server::refuse_unbounded_body(const httplib::Request& req, httplib::Response& res) {
  auto te = req.get_header_value("Transfer-Encoding");
  std::transform(te.begin(), te.end(), te.begin(), [](unsigned char c) { return std::tolower(c); });
  const bool chunked = te.find("chunked") != std::string::npos;
  const bool with_body = req.method == "POST" || req.method == "PUT" || req.method == "PATCH";
  if (!chunked && !(with_body && te.empty() && !req.has_header("Content-Length")))
    return false;
  send_error(res, 411, "invalid_request_error",
             chunked ? "chunked request bodies are not accepted: send the body with a Content-Length (at most " +
                           std::to_string(opt_.max_body_bytes) + " bytes)"
                     : req.method + " " + req.path.substr(0, 200) +
                           " has no body: send one with a Content-Length header (curl -d or --data-binary)");
  if (chunked) res.set_header("Connection", "close");  // the unread body must not be parsed as a request
  metrics_.request("unmatched", req.method, 411, 0);
  return true;
}

// Errors httplib answers itself (413, 400 on a broken request line or multipart body, ...):
// give them the JSON shape too. Our own error bodies are left alone.
bool Server::shape_httplib_error(const httplib::Request& req, httplib::Response& res) {
  if (!res.body.empty()) return false;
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
    return true;
  }
  std::string msg = res.status == 413 ? "the request body is larger than the limit of " +
                                            std::to_string(opt_.max_body_bytes) + " bytes"
                    : res.status == 404 ? "no route " + req.path.substr(0, 200)
                                        : "the request could not be read (HTTP " + std::to_string(res.status) + ")";
  send_error(res, res.status, error_type_for(res.status), msg);
  metrics_.request("unmatched", req.method.empty() ? "UNKNOWN" : req.method, res.status, 0);
  return true;
}

Server::~Server() {
  stop();
  routes_.reset();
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

void Server::attach(std::shared_ptr<Engine> engine) { routes_->attach(std::move(engine)); }

const std::string& Server::jobs_description() const { return routes_->jobs_description(); }

std::shared_ptr<Engine> Server::engine() const { return routes_ ? routes_->engine() : nullptr; }

void Server::stop() {
  // httplib's stop() does nothing until its listen loop runs, so a stop that comes right
  // after run() began (a model that fails to load at start-up) would leave run() serving
  // for ever. Either run() sees stopping_ and never listens, or this sees run_started_ and
  // waits for the loop before stopping it.
  stopping_ = true;
  if (impl_ && run_started_)
    for (int i = 0; i < 500 && !impl_->srv.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (impl_) impl_->srv.stop();
  if (routes_) routes_->stop();
}

}  // namespace sieve::server
