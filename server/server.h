// The Sieve HTTP server: one route table (Routes, routes.h) over cpp-httplib, every handler
// wrapped once so that errors leave only as {"error": {"code", "type", "message"}} with the
// matching status: ApiError as its own 4xx/5xx, anything else as a 500 with a request id.
// Listening starts before the model loads (liveness answers at once, readiness says 503
// until attach() hands over a started engine). Inference happens on the engine's workers;
// HTTP threads parse, submit and wait, so /v1/health and /metrics never wait for the model.
//
// Thread-safety: configure, then bind() and run() on one thread; attach(), drain() and stop()
// may be called from any thread while run() blocks.
#pragma once
#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "lang/preference_parser.h"
#include "server/act.h"
#include "server/engine.h"
#include "server/metrics.h"
#include "server/options.h"

namespace httplib {
class Server;
struct Request;
struct Response;
}  // namespace httplib

namespace sieve::server {

class Routes;

// Constant-time in the key's content: compares `given` with every key, whatever matches.
bool key_matches(const std::string& given, const std::vector<std::string>& keys);

class Server {
 public:
  explicit Server(ServerOptions opt);
  ~Server();

  // Binds the listening socket; returns false (with a reason in *err) if it cannot.
  bool bind(std::string* err);
  int port() const { return port_; }
  // Serves until stop(). Returns after in-flight requests finished.
  void run();
  // Hands over a started engine: from now on /v1/ready is 200 and act routes work.
  void attach(std::shared_ptr<Engine> engine);
  // Starts refusing act requests with 503 (graceful shutdown step 1).
  void drain() { draining_ = true; }
  // Stops listening and closes idle connections; run() returns when in-flight ones end.
  // Also stops the evaluation jobs between episodes (a running job resumes next start).
  void stop();

  Metrics& metrics() { return metrics_; }
  // Where evaluation jobs live, in words (no password).
  const std::string& jobs_description() const;
  std::shared_ptr<Engine> engine() const;

 private:
  // Every request httplib reads: the route table, CORS, the API key, the handler, errors as
  // JSON, metrics and the access log.
  void dispatch(const httplib::Request& req, httplib::Response& res);
  // Answers 411 before any body is read when httplib could not bound it; true if it did.
  bool refuse_unbounded_body(const httplib::Request& req, httplib::Response& res);
  // Gives the errors httplib answers itself the JSON error shape; true if it did.
  bool shape_httplib_error(const httplib::Request& req, httplib::Response& res);

  struct Impl;
  std::unique_ptr<Impl> impl_;
  ServerOptions opt_;
  Metrics metrics_;
  int port_ = 0;
  std::atomic<bool> draining_{false};
  std::atomic<bool> run_started_{false}, stopping_{false};  // see stop()
  std::unique_ptr<Routes> routes_;      // the handlers and what they share (routes.h)
};

}  // namespace sieve::server
