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

// The options of `sieve serve`: CLI11 binds straight into the server's and the engine's
// option structs, whose initialisers are the one copy of every default (--help shows them).
struct ServeArgs {
  sieve::server::ServerOptions server;
  sieve::server::EngineOptions engine;
  // Only the command line has these.
  std::string model;
  bool init_random = false;
  uint64_t init_seed = 1;
  std::string save_init;
  std::string api_key_file;
  bool no_batching = false;                                             // engine.batching = false
  double max_body_mb = static_cast<double>(server.max_body_bytes) / (1 << 20);  // server.max_body_bytes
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
  ServerOptions so = a.server;
  EngineOptions eo = a.engine;
  if (so.port < 0 || so.port > 65535) throw sieve::app::UsageError("--port must be in 0..65535");
  if (!(so.default_keep_ratio > 0 && so.default_keep_ratio <= 1)) throw sieve::app::UsageError("--keep must be in (0, 1]");
  if (eo.workers < 1 || eo.max_batch < 1 || eo.queue_capacity < 1 || so.http_threads < 4)
    throw sieve::app::UsageError("--workers, --max-batch, --queue must be >= 1 and --http-threads >= 4");
  if (!(a.max_body_mb > 0 && a.max_body_mb <= 4096)) throw sieve::app::UsageError("--max-body-mb must be in (0, 4096]");
  std::string model_path = a.model;
  if (model_path.empty() && !a.init_random) {
    model_path = sieve::sieve_path("models/default.ckpt");
    if (!std::ifstream(model_path).good())
      throw sieve::app::UsageError("no --model given and no default model at " + model_path +
                                   "; pass --model CKPT, or --init-random for an untrained policy");
  }
  if (!a.model.empty() && a.init_random)
    throw sieve::app::UsageError("give --model or --init-random, not both");

  so.max_body_bytes = static_cast<size_t>(a.max_body_mb * 1024 * 1024);
  eo.batching = !a.no_batching;
  if (!a.api_key_file.empty()) {
    try {
      so.api_keys = read_api_keys(a.api_key_file);
    } catch (const std::exception& e) {
      throw sieve::app::UsageError(e.what());
    }
  }
  if (so.eval_workers < 1 || so.eval_queue < 1) throw sieve::app::UsageError("--eval-workers and --eval-queue must be >= 1");
  if (so.eval_nice < 0 || so.eval_nice > 19) throw sieve::app::UsageError("--eval-nice must be in 0..19");
  if (eo.worker_nice < 0 || eo.worker_nice > 19) throw sieve::app::UsageError("--worker-nice must be in 0..19");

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
  std::printf("sieve serve: listening on http://%s:%d\n", so.host.c_str(), server.port());
  std::fflush(stdout);
  spdlog::info("evaluation jobs: {}", server.jobs_description());
  if (so.api_keys.empty()) spdlog::info("no API key required (pass --api-key-file to require one)");
  else spdlog::info("{} API key(s) loaded", so.api_keys.size());
  std::thread http([&] { server.run(); });

  std::shared_ptr<Engine> engine;
  try {
    ModelBundle m = a.init_random ? random_bundle(a.init_seed) : load_model(model_path);
    if (!m.trained) spdlog::warn("serving an UNTRAINED policy ({}): actions are meaningless", m.version);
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
               eo.batching ? "on" : "off");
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
  s->add_option("--init-seed", a->init_seed, "seed of --init-random / --save-init")->capture_default_str()
      ->check(sieve::app::kNonNegativeInteger);
  s->add_option("--save-init", a->save_init, "write the untrained policy to this checkpoint and exit");
  s->add_option("--host", a->server.host, "address to listen on")->capture_default_str();
  s->add_option("--port", a->server.port, "port (0: any free port, printed on stdout)")->capture_default_str();
  s->add_option("--data-dir", a->server.data_dir,
                "folder for the evaluation-job database and videos (created; without it jobs are kept in memory)");
  s->add_option("--job-store", a->server.job_store,
                "PostgreSQL connection string (postgresql://user:password@host/db) of a job store that several "
                "replicas share (or $SIEVE_JOB_STORE; keep the password out of the command line with "
                "PGPASSWORD or ~/.pgpass); default: SQLite under --data-dir (docs/replicas.md)")
      ->envname("SIEVE_JOB_STORE");
  s->add_option("--job-lease-s", a->server.job_lease_s,
                "seconds a replica holds a claimed work unit without renewing (a dead replica's units wait this long)")
      ->capture_default_str()->check(CLI::Range(2.0, 3600.0));
  s->add_option("--replica", a->server.replica, "this server's name in the job store (default host-pid-random)");
  s->add_option("--runs-dir", a->server.runs_dir, "training run folder shown by /v1/training (default: the checkpoint manifest's run_dir)");
  s->add_option("--eval-workers", a->server.eval_workers, "lanes running evaluation-job work units (a process each; threads for episodes with videos)")->capture_default_str();
  s->add_option("--eval-queue", a->server.eval_queue, "evaluation jobs waiting before 429")->capture_default_str()
      ->check(sieve::app::kNonNegativeInteger);
  s->add_option("--eval-nice", a->server.eval_nice, "niceness of the evaluation threads (0..19)")->capture_default_str();
  s->add_option("--api-key-file", a->api_key_file, "require one of these keys (one a line) on all but health, readiness, dashboard");
  s->add_option("--cors-origin", a->server.cors_origins, "allowed browser Origin (repeatable; * for any)");
  s->add_option("--allow-policy-host", a->server.allow_policy_hosts,
                "host (or host:port) whose policy servers evaluation jobs may call (repeatable; default none, "
                "loopback included)");
  s->add_option("--workers", a->engine.workers, "inference threads")->capture_default_str();
  s->add_option("--max-batch", a->engine.max_batch, "requests per model execution")->capture_default_str();
  s->add_option("--max-wait-us", a->engine.max_wait_us, "longest wait for a fuller batch")->capture_default_str();
  s->add_flag("--no-batching", a->no_batching, "one request per model execution");
  s->add_option("--queue", a->engine.queue_capacity, "pending act requests before 429")->capture_default_str()
      ->check(sieve::app::kNonNegativeInteger);
  s->add_option("--worker-nice", a->engine.worker_nice, "niceness of the inference threads (0..19)")->capture_default_str();
  s->add_option("--eigen-threads", a->engine.eigen_threads, "threads inside one GEMM (0: Eigen's default)")->capture_default_str();
  s->add_option("--http-threads", a->server.http_threads, "HTTP connections served at once")->capture_default_str();
  s->add_option("--max-body-mb", a->max_body_mb, "request body limit (MiB, at most 4096)")->capture_default_str();
  s->add_option("--max-image-side", a->server.limits.max_image_side, "largest image side accepted (pixels)")->capture_default_str();
  s->add_option("--keep", a->server.default_keep_ratio, "default keep ratio")->capture_default_str();
  s->add_option("--request-timeout", a->server.request_timeout_s, "seconds to wait for the model before 504")->capture_default_str();
  s->add_flag("--access-log", a->server.access_log, "log one JSON line per request on stderr (probes excluded)");
  return [a] { return run(*a); };
});

}  // namespace
