// Evaluation episodes on the calling thread and in worker processes (the "episode" job kind).
// See episode_workers.h.
#include "eval/episode_workers.h"

#include <cstdio>
#include <stdexcept>

#include "common/binio.h"
#include "common/files.h"
#include "eval/eval.h"
#include "eval/threads.h"

namespace sieve::eval {

namespace {

// Passes a recorder every step the policy takes (a PolicyController or a RemoteController).
template <class Inner>
class RecordingController : public sim::Controller {
 public:
  RecordingController(Inner& inner, EpisodeRecorder& rec) : inner_(inner), rec_(rec) {}
  void begin(sim::Env& env, const sim::EpisodeSpec& spec) override { inner_.begin(env, spec); }
  sim::Action act(sim::Env& env, const sim::Observation& obs) override {
    sim::Action a = inner_.act(env, obs);
    rec_.step(env, inner_.last_kept());
    return a;
  }

 private:
  Inner& inner_;
  EpisodeRecorder& rec_;
};

constexpr char kJobMagic[9] = "SIEVEJOB";
constexpr char kOutcomeMagic[9] = "SIEVEOUT";

// An episode job's request after the policy file's path.
void put_job(BinaryWriter& w, const EpisodeJob& j) {
  w.put_string(j.task);
  w.put_string(j.perturbation);
  w.put<double>(j.keep_ratio);
  w.put<float>(j.preference[0]);
  w.put<float>(j.preference[1]);
  w.put<int32_t>(j.exec_steps);
  w.put<int32_t>(static_cast<int32_t>(j.ranking));
  w.put<uint64_t>(j.seed);
}

std::string describe(const EpisodeJob& j) {
  return "episode " + j.task + " seed " + std::to_string(j.seed) + " (" + j.perturbation + ", keep " +
         std::to_string(j.keep_ratio).substr(0, 4) + ")";
}

// The worker's side: one evaluation episode with the policy the job names.
void serve_episode(const WorkerPolicy& wp, BinaryReader& r, BinaryWriter& w) {
  static std::unique_ptr<EpisodeRunner> runner;
  static long built_for = -1;
  EpisodeJob j;
  j.task = r.get_string();
  j.perturbation = r.get_string();
  j.keep_ratio = r.get<double>();
  j.preference[0] = r.get<float>();
  j.preference[1] = r.get<float>();
  j.exec_steps = r.get<int32_t>();
  j.ranking = static_cast<policy::Ranking>(r.get<int32_t>());
  j.seed = r.get<uint64_t>();
  if (!runner || built_for != wp.generation) {
    runner = std::make_unique<EpisodeRunner>(*wp.pol, wp.ck->tokenizer);
    built_for = wp.generation;
  }
  const EpisodeOutcome o = runner->run(j);
  w.put<uint8_t>(o.success ? 1 : 0);
  w.put<int32_t>(o.length);
  w.put<double>(o.returns[0]);
  w.put<double>(o.returns[1]);
  w.put<double>(o.mean_kept);
}

const PoolJobKind episode_kind("episode", kJobMagic, kOutcomeMagic, 1, on_worker_policy(serve_episode));

}  // namespace

PolicyFile::PolicyFile(const policy::Policy& p, const policy::Tokenizer& tok) {
  path_ = make_temp_file("sieve-policy-");
  if (path_.empty()) throw std::runtime_error("cannot create a temporary file for the policy");
  try {
    policy::save_checkpoint(path_, p, tok, "{}");
  } catch (...) {
    std::remove(path_.c_str());
    throw;
  }
}

PolicyFile::~PolicyFile() { std::remove(path_.c_str()); }

PoolJobKind::Serve on_worker_policy(PolicyServe serve) {
  return [serve = std::move(serve)](BinaryReader& request, BinaryWriter& reply) {
    static SingleThreadOmp one_thread;
    const WorkerPolicy& wp = worker_policy(request.get_string());
    serve(wp, request, reply);
  };
}

PoolJob policy_job(const PoolJobKind& kind, const std::string& ckpt_path, const std::function<void(BinaryWriter&)>& put,
                   std::string name) {
  return kind.job(
      [&](BinaryWriter& w) {
        w.put_string(ckpt_path);
        put(w);
      },
      std::move(name));
}

const WorkerPolicy& worker_policy(const std::string& path) {
  static WorkerPolicy wp;
  static std::string loaded;
  if (!wp.pol || loaded != path) {
    wp.pol.reset();
    wp.ck.reset();
    loaded.clear();
    try {
      wp.ck = std::make_unique<policy::Checkpoint>(policy::load_checkpoint(path));
      wp.pol = std::make_unique<policy::Policy>(wp.ck->make_policy());
    } catch (const std::exception& e) {
      wp.ck.reset();
      throw std::runtime_error(std::string("cannot load the policy: ") + e.what());
    }
    loaded = path;
    ++wp.generation;
  }
  return wp;
}

EpisodeRunner::EpisodeRunner(const policy::Policy& policy, const policy::Tokenizer& tok)
    : policy_(policy), ctl_(policy, tok, PolicyRunConfig{}) {}

namespace {

// The runner's Env for a job's task and perturbation, made on first use.
sim::Env& job_env(std::map<std::string, std::unique_ptr<sim::Env>>& envs, const EpisodeJob& job,
                  const sim::Perturbation& perturb, int image_size) {
  auto& env = envs[job.task + "|" + job.perturbation];
  if (!env) {
    sim::EnvConfig ec;
    ec.image_size = image_size;
    ec.lazy_images = true;
    ec.perturb = perturb;
    env = std::make_unique<sim::Env>(job.task, ec);
  }
  return *env;
}

EpisodeOutcome outcome_of(const sim::EpisodeResult& res, double mean_kept) {
  EpisodeOutcome o;
  o.success = res.success;
  o.length = res.length;
  o.returns = res.returns;
  o.mean_kept = mean_kept;
  return o;
}

sim::EpisodeSpec job_spec(const EpisodeJob& job, const sim::Perturbation& perturb) {
  sim::EpisodeSpec spec;
  spec.task = job.task;
  spec.seed = job.seed;
  spec.perturb = perturb;
  return spec;
}

}  // namespace

EpisodeOutcome EpisodeRunner::run(const EpisodeJob& job, EpisodeRecorder* rec) {
  const sim::Perturbation perturb = sim::Perturbation::parse(job.perturbation);
  sim::Env& env = job_env(envs_, job, perturb, policy_.config().image_size);
  PolicyRunConfig rc;
  rc.keep_ratio = job.keep_ratio;
  rc.preference = job.preference;
  rc.exec_steps = job.exec_steps;
  rc.ranking = job.ranking;
  ctl_.set_config(rc);
  const sim::EpisodeSpec spec = job_spec(job, perturb);
  sim::EpisodeResult res;
  if (rec) {
    RecordingController<PolicyController> rc_ctl(ctl_, *rec);
    res = sim::run_episode(env, rc_ctl, spec, false);
  } else {
    res = sim::run_episode(env, ctl_, spec, false);
  }
  return outcome_of(res, ctl_.mean_kept());
}

RemoteEpisodeRunner::RemoteEpisodeRunner(const RemotePolicy& p, const RemoteInfo& info, RemoteStats& stats)
    : info_(info), ctl_(p, info, stats) {}

EpisodeOutcome RemoteEpisodeRunner::run(const EpisodeJob& job, const std::string& preference_label,
                                        EpisodeRecorder* rec) {
  const sim::Perturbation perturb = sim::Perturbation::parse(job.perturbation);
  sim::Env& env = job_env(envs_, job, perturb, info_.image_size);
  ctl_.set_episode(job.keep_ratio, job.preference, preference_label, job.exec_steps);
  const sim::EpisodeSpec spec = job_spec(job, perturb);
  sim::EpisodeResult res;
  try {
    if (rec) {
      RecordingController<RemoteController> rc_ctl(ctl_, *rec);
      res = sim::run_episode(env, rc_ctl, spec, false);
    } else {
      res = sim::run_episode(env, ctl_, spec, false);
    }
  } catch (const PolicyCallError& e) {
    EpisodeOutcome o;
    o.policy_error = true;
    o.error = e.what();
    return o;
  }
  return outcome_of(res, ctl_.mean_kept());
}

void run_in_worker_processes(const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs, int workers,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop) {
  WorkerPool pool(workers);
  run_in_worker_processes(pool, ckpt_path, jobs, on_done, should_stop);
}

void run_in_worker_processes(WorkerPool& pool, const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop) {
  std::vector<PoolJob> pj;
  pj.reserve(jobs.size());
  for (const auto& j : jobs)
    pj.push_back(policy_job(episode_kind, ckpt_path, [&](BinaryWriter& w) { put_job(w, j); }, describe(j)));
  episode_kind.run(pool, pj, [&](size_t i, BinaryReader& r) {
    EpisodeOutcome o;
    o.success = r.get<uint8_t>() != 0;
    o.length = r.get<int32_t>();
    o.returns = {r.get<double>(), r.get<double>()};
    o.mean_kept = r.get<double>();
    on_done(i, o);
  }, should_stop);
}

}  // namespace sieve::eval
