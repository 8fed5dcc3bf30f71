// The options of the Sieve HTTP server (ServerOptions), shared by the route handlers
// (routes.h) and the transport (server.h) without either including the other, and the two
// checks made on them: a policy URL against allow_policy_hosts, and the API key file.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "server/act.h"

namespace sieve::server {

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

}  // namespace sieve::server
