// `sieve serve`: the REST policy server (server/). Listens first (liveness at once), loads the
// model, warms it up and measures forward latency per token budget, then reports ready.
// SIGTERM / SIGINT drain: act requests get 503, in-flight ones finish, the process exits 0.
//
//   sieve serve [--model models/default.ckpt] [--host 127.0.0.1] [--port 8080]
//   sieve serve --init-random            # an untrained policy, for demos and tests
//   sieve serve --save-init CKPT         # write that untrained policy as a checkpoint and exit
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdio>
#include <fstream>
#include <memory>
#include <thread>

#include "app/cli.h"
#include "common/files.h"
#include "common/paths.h"
#include "policy/checkpoint.h"
#include "server/server.h"
#include "sim/task.h"

namespace {

struct ServeArgs {
  std::string model;
  bool init_random = false;
  uint64_t init_seed = 1;
  std::string save_init;
  std::string host = "127.0.0.1";
  int port = 8080;
  std::string data_dir;
  std::string runs_dir;
  int eval_workers = 1;
  int eval_queue = 16;
  int eval_nice = 10;
  std::string api_key_file;
  std::vector<std::string> cors;
  int workers = 1;
  int max_batch = 16;
  int max_wait_us = 2000;
  bool no_batching = false;
  int queue = 256;
  int worker_nice = 0;
  int eigen_threads = 1;
  int http_threads = 128;
  double max_body_mb = 8;
  int max_image_side = 1024;
  double keep = 0.5;
  int request_timeout = 30;
  bool access_log = false;
};

std::vector<std::string> all_instructions() {
  std::vector<std::string> out;
  for (auto& name : sieve::sim::all_task_names())
    for (auto& s : sieve::sim::make_task(name)->instructions()) out.push_back(s);
  return out;
}

sieve::server::ModelBundle random_bundle(uint64_t seed) {
  return sieve::server::random_model(sieve::policy::PolicyConfig{}, seed, all_instructions());
}

int run(const ServeArgs& a) {
  using namespace sieve::server;
  if (!a.save_init.empty()) {
    auto m = random_bundle(a.init_seed);
    sieve::policy::save_checkpoint(a.save_init, m.policy, m.tokenizer, m.metadata);
    std::printf("wrote an untrained checkpoint (seed %llu) to %s\n",
                static_cast<unsigned long long>(a.init_seed), a.save_init.c_str());
    return 0;
  }
  if (a.port < 0 || a.port > 65535) throw sieve::app::UsageError("--port must be in 0..65535");
  if (!(a.keep > 0 && a.keep <= 1)) throw sieve::app::UsageError("--keep must be in (0, 1]");
  if (a.workers < 1 || a.max_batch < 1 || a.queue < 1 || a.http_threads < 4)
    throw sieve::app::UsageError("--workers, --max-batch, --queue must be >= 1 and --http-threads >= 4");
  if (!(a.max_body_mb > 0)) throw sieve::app::UsageError("--max-body-mb must be > 0");
  std::string model_path = a.model;
  if (model_path.empty() && !a.init_random) {
    model_path = sieve::sieve_path("models/default.ckpt");
    if (!std::ifstream(model_path).good())
      throw sieve::app::UsageError("no --model given and no default model at " + model_path +
                                   "; pass --model CKPT, or --init-random for an untrained policy");
  }
  if (!a.model.empty() && a.init_random)
    throw sieve::app::UsageError("give --model or --init-random, not both");

  ServerOptions so;
  so.host = a.host;
  so.port = a.port;
  so.cors_origins = a.cors;
  so.http_threads = a.http_threads;
  so.max_body_bytes = static_cast<size_t>(a.max_body_mb * 1024 * 1024);
  so.limits.max_image_side = a.max_image_side;
  so.default_keep_ratio = a.keep;
  so.request_timeout_s = a.request_timeout;
  so.access_log = a.access_log;
  if (!a.api_key_file.empty()) {
    try {
      so.api_keys = read_api_keys(a.api_key_file);
    } catch (const std::exception& e) {
      throw sieve::app::UsageError(e.what());
    }
  }
  if (a.eval_workers < 1 || a.eval_queue < 1) throw sieve::app::UsageError("--eval-workers and --eval-queue must be >= 1");
  if (a.eval_nice < 0 || a.eval_nice > 19) throw sieve::app::UsageError("--eval-nice must be in 0..19");
  so.data_dir = a.data_dir;
  so.runs_dir = a.runs_dir;
  so.eval_workers = a.eval_workers;
  so.eval_queue = static_cast<size_t>(a.eval_queue);
  so.eval_nice = a.eval_nice;

  // Signals go to a sigwait below, not to whichever thread runs; block them before threads start.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  Server server(so);
  std::string err;
  if (!server.bind(&err)) {
    spdlog::error("{}", err);
    return 1;
  }
  std::printf("sieve serve: listening on http://%s:%d\n", a.host.c_str(), server.port());
  std::fflush(stdout);
  if (so.api_keys.empty()) spdlog::info("no API key required (pass --api-key-file to require one)");
  else spdlog::info("{} API key(s) loaded", so.api_keys.size());
  std::thread http([&] { server.run(); });

  std::shared_ptr<Engine> engine;
  try {
    ModelBundle m = a.init_random ? random_bundle(a.init_seed) : load_model(model_path);
    if (!m.trained) spdlog::warn("serving an UNTRAINED policy ({}): actions are meaningless", m.version);
    EngineOptions eo;
    eo.workers = a.workers;
    eo.max_batch = a.max_batch;
    eo.max_wait_us = a.max_wait_us;
    eo.batching = !a.no_batching;
    eo.queue_capacity = static_cast<size_t>(a.queue);
    eo.worker_nice = a.worker_nice;
    eo.eigen_threads = a.eigen_threads;
    engine = std::make_shared<Engine>(std::move(m), eo, &server.metrics());
    engine->start();
  } catch (const std::exception& e) {
    spdlog::error("cannot load the model: {}", e.what());
    server.stop();
    http.join();
    return 1;
  }
  server.attach(engine);
  auto t = engine->timing_table();
  spdlog::info("ready: {} {} ({}), forward {:.2f} ms at k={} .. {:.2f} ms at k={}, batching {}",
               engine->model().name, engine->model().version, engine->model().hash.substr(0, 19),
               t.front().second, t.front().first, t.back().second, t.back().first,
               a.no_batching ? "off" : "on");
  std::printf("sieve serve: ready\n");
  std::fflush(stdout);

  int sig = 0;
  sigwait(&sigs, &sig);
  spdlog::info("signal {}: draining", sig);
  server.drain();
  server.stop();
  http.join();
  engine->stop();
  spdlog::info("stopped");
  return 0;
}

sieve::app::CommandRegistrar reg("serve", [](CLI::App& root) -> sieve::app::CommandFn {
  auto a = std::make_shared<ServeArgs>();
  auto* s = root.add_subcommand("serve", "Serve the policy over HTTP (REST /v1, OpenVLA /act, /metrics)");
  s->add_option("--model", a->model, "checkpoint to serve (default models/default.ckpt)");
  s->add_flag("--init-random", a->init_random, "serve a freshly initialised (untrained) policy");
  s->add_option("--init-seed", a->init_seed, "seed of --init-random / --save-init");
  s->add_option("--save-init", a->save_init, "write the untrained policy to this checkpoint and exit");
  s->add_option("--host", a->host, "address to listen on")->capture_default_str();
  s->add_option("--port", a->port, "port (0: any free port, printed on stdout)")->capture_default_str();
  s->add_option("--data-dir", a->data_dir,
                "folder for the evaluation-job database and videos (created; without it jobs are kept in memory)");
  s->add_option("--runs-dir", a->runs_dir, "training run folder shown by /v1/training (default: the checkpoint manifest's run_dir)");
  s->add_option("--eval-workers", a->eval_workers, "threads running evaluation-job episodes")->capture_default_str();
  s->add_option("--eval-queue", a->eval_queue, "evaluation jobs waiting before 429")->capture_default_str();
  s->add_option("--eval-nice", a->eval_nice, "niceness of the evaluation threads (0..19)")->capture_default_str();
  s->add_option("--api-key-file", a->api_key_file, "require one of these keys (one a line) on all but health, readiness, dashboard");
  s->add_option("--cors-origin", a->cors, "allowed browser Origin (repeatable; * for any)");
  s->add_option("--workers", a->workers, "inference threads")->capture_default_str();
  s->add_option("--max-batch", a->max_batch, "requests per model execution")->capture_default_str();
  s->add_option("--max-wait-us", a->max_wait_us, "longest wait for a fuller batch")->capture_default_str();
  s->add_flag("--no-batching", a->no_batching, "one request per model execution");
  s->add_option("--queue", a->queue, "pending act requests before 429")->capture_default_str();
  s->add_option("--worker-nice", a->worker_nice, "niceness of the inference threads (0..19)")->capture_default_str();
  s->add_option("--eigen-threads", a->eigen_threads, "threads inside one GEMM (0: Eigen's default)")->capture_default_str();
  s->add_option("--http-threads", a->http_threads, "HTTP connections served at once")->capture_default_str();
  s->add_option("--max-body-mb", a->max_body_mb, "request body limit (MiB)")->capture_default_str();
  s->add_option("--max-image-side", a->max_image_side, "largest image side accepted (pixels)")->capture_default_str();
  s->add_option("--keep", a->keep, "default keep ratio")->capture_default_str();
  s->add_option("--request-timeout", a->request_timeout, "seconds to wait for the model before 504")->capture_default_str();
  s->add_flag("--access-log", a->access_log, "log one JSON line per request on stderr (probes excluded)");
  return [a] { return run(*a); };
});

}  // namespace
