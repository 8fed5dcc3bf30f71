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

namespace httplib {
class Server;
struct Request;
struct Response;
}  // namespace httplib

namespace sieve::server {

class Routes;

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                      // 0: any free port (see port())
  std::vector<std::string> api_keys;    // empty: no key required
  std::vector<std::string> cors_origins;  // allowed Origin values; "*" allows any
  size_t max_body_bytes = 8u << 20;     // larger bodies: 413
  int http_threads = 128;               // connections served at once (keep-alive holds one)
  int read_timeout_s = 10, write_timeout_s = 10;
  int request_timeout_s = 30;           // longest wait for the model: 504 after
  double default_keep_ratio = 0.5;
  Limits limits;
  std::string dashboard_dir;            // folder holding index.html ("" = sieve_path("dashboard"))
  std::string openapi_path;             // api/openapi.yaml served at /v1/openapi.yaml
  bool access_log = false;              // one JSON line per request on stderr (probes excluded)
  // Evaluation jobs (see eval_jobs.h).
  std::string data_dir;                 // jobs.sqlite and videos/; "" keeps jobs in memory
  std::string job_store;                // postgresql://... shared by replicas; "" : SQLite (data_dir)
  double job_lease_s = 30;              // a claimed work unit's lease (renewed each second)
  std::string replica;                  // this server's name in a shared job store ("": host-pid-random)
  std::string runs_dir;                 // training run folder for /v1/training ("" = the manifest's)
  int eval_workers = 1;                 // lanes running work units of jobs (a process each; threads with videos)
  size_t eval_queue = 16;               // queued jobs before POST /v1/evaluations answers 429
  int eval_nice = 10;                   // niceness of the evaluation threads
  // Hosts whose policies evaluation jobs may call ("host" or "host:port"); empty: none, so a
  // job naming a remote policy is refused with 422 before any connection is made.
  std::vector<std::string> allow_policy_hosts;
};

// Whether a policy URL's host (and port) is allowed by the list: an entry "host" allows any
// port of that host, "host:port" ([v6]:port for IPv6) that port only; names compare without
// case and are not resolved, so "localhost" and "127.0.0.1" are different entries.
bool policy_host_allowed(const std::string& url, const std::vector<std::string>& allowed);

// Reads API keys from a file: one a line, blank lines and '#' comments ignored. Throws
// std::runtime_error if the file cannot be read or holds no key.
std::vector<std::string> read_api_keys(const std::string& path);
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
