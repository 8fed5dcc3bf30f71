// The route handlers of the Sieve HTTP server, each a named member of Routes (named
// <verb>_<resource>), and the route table that maps method and path to them. Routes holds
// what the handlers share — the options, the metrics, the engine and its preference parser,
// the evaluation jobs and the renderer — so a handler runs on a plain httplib::Request and
// Response, without a socket (tests/server/routes_test.cc). The transport (binding,
// dispatch, CORS, authentication, turning exceptions into error bodies) is server.cc's.
//
// Handlers throw ApiError for what the client got wrong; anything else they throw is the
// server's fault and leaves as a 500. Thread-safety: handlers run on many HTTP threads at
// once; attach() may be called from any thread while they run.
#pragma once
#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "lang/preference_parser.h"
#include "server/engine.h"
#include "server/http.h"
#include "server/metrics.h"
#include "server/options.h"

namespace sieve::server {

class JobRunner;
class RenderService;

class Routes {
 public:
  // Opens the job storage (open_job_storage(opt.data_dir)), starts the evaluation-job runner
  // and the renderer. opt, metrics and draining must outlive the Routes.
  Routes(const ServerOptions& opt, Metrics& metrics, const std::atomic<bool>& draining);
  ~Routes();

  // Hands over a started engine (and the parser built from its vocabulary).
  void attach(std::shared_ptr<Engine> engine);
  // The attached engine, or nullptr while the model loads.
  std::shared_ptr<Engine> engine() const;
  // Stops the evaluation jobs between episodes and the renderer.
  void stop();
  // Where evaluation jobs live, in words, for the start-up log (no password).
  const std::string& jobs_description() const { return jobs_description_; }

  using Handler = void (Routes::*)(const httplib::Request&, httplib::Response&);
  struct Route {
    std::string method;
    std::string path;  // a pattern: "{id}" one segment, a final "*" the rest (see path_matches)
    bool is_public;    // served without an API key
    Handler fn;
  };
  // Every route the server answers, in matching order.
  static const std::vector<Route>& table();

  // ---- liveness, readiness, the model, metrics, the contract, the dashboard ----
  void get_health(const httplib::Request& req, httplib::Response& res);
  void get_ready(const httplib::Request& req, httplib::Response& res);
  void get_model(const httplib::Request& req, httplib::Response& res);
  void get_metrics(const httplib::Request& req, httplib::Response& res);
  void get_openapi(const httplib::Request& req, httplib::Response& res);
  void get_dashboard(const httplib::Request& req, httplib::Response& res);
  void get_dashboard_asset(const httplib::Request& req, httplib::Response& res);
  // ---- inference: Sieve's JSON/multipart act, its overlay PNG, OpenVLA's /act ----
  void post_act(const httplib::Request& req, httplib::Response& res);
  void post_act_overlay(const httplib::Request& req, httplib::Response& res);
  void post_openvla_act(const httplib::Request& req, httplib::Response& res);
  // ---- evaluation jobs ----
  void post_evaluations(const httplib::Request& req, httplib::Response& res);
  void get_evaluations(const httplib::Request& req, httplib::Response& res);
  void get_evaluation(const httplib::Request& req, httplib::Response& res);
  void delete_evaluation(const httplib::Request& req, httplib::Response& res);
  void get_evaluation_csv(const httplib::Request& req, httplib::Response& res);
  void get_evaluation_episodes(const httplib::Request& req, httplib::Response& res);
  void get_episode_video(const httplib::Request& req, httplib::Response& res);
  // ---- the benchmark for the dashboard: renders, tasks, training curves ----
  void post_render(const httplib::Request& req, httplib::Response& res);
  void get_tasks(const httplib::Request& req, httplib::Response& res);
  void get_training(const httplib::Request& req, httplib::Response& res);

 private:
  enum class ActKind { kJson, kOverlay, kOpenVla };
  // The three act routes: parse -> validate -> submit -> wait -> answer in kind's format.
  void act(const httplib::Request& req, httplib::Response& res, ActKind kind);
  // The engine and its parser, taken together under the lock.
  std::pair<std::shared_ptr<Engine>, std::shared_ptr<const lang::PreferenceParser>> model() const;

  const ServerOptions& opt_;
  Metrics& metrics_;
  const std::atomic<bool>& draining_;
  mutable std::mutex engine_mu_;
  std::shared_ptr<Engine> engine_;
  std::shared_ptr<const lang::PreferenceParser> parser_;
  std::string temp_video_dir_;  // videos without a data dir (removed by the destructor)
  std::unique_ptr<JobRunner> jobs_;
  std::string jobs_description_;
  std::unique_ptr<RenderService> render_;
};

}  // namespace sieve::server
