// `sieve trace`: runs the scripted expert on one episode and prints each step as CSV
// (state, action, progress, rewards) — for inspecting tasks and experts. With --model the
// policy acts instead, exactly as `sieve eval` runs that seed, and each row also shows the
// expert's phase and the action it would take in that state: where a failed evaluation
// episode left the expert's plan.
#include <cstdio>
#include <optional>

#include "app/cli.h"
#include "learn/controller.h"
#include "learn/grid_spec.h"
#include "policy/checkpoint.h"
#include "sim/env.h"

namespace sieve::app {
namespace {

struct TraceArgs {
  std::string task = "button-press", perturb = "none";
  uint64_t seed = 0;
  double speed = 1.0, smoothness = 0.0;
  bool contacts = false;
  std::string model, preference = "balanced";
  double keep = 0.5;
  int exec = 2;
};

void print_contacts(const sim::Env& env) {
  const mjModel* m = env.model();
  const mjData* d = env.data();
  for (int i = 0; i < d->ncon; ++i) {
    const char* g1 = mj_id2name(m, mjOBJ_GEOM, d->contact[i].geom1);
    const char* g2 = mj_id2name(m, mjOBJ_GEOM, d->contact[i].geom2);
    std::printf("# step %d contact %s - %s (dist %.4f)\n", env.steps(), g1 ? g1 : "?", g2 ? g2 : "?",
                d->contact[i].dist);
  }
}

int run_trace(const TraceArgs& a) {
  sim::EnvConfig cfg;
  cfg.render = false;
  learn::PolicyRunConfig rc;
  try {
    cfg.perturb = sim::Perturbation::parse(a.perturb);
    sim::resolve_tasks(a.task);
    rc.preference = learn::parse_preference_item(a.preference).w;
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (!(a.keep > 0 && a.keep <= 1)) throw UsageError("--keep must lie in (0, 1]");
  rc.keep_ratio = a.keep;
  rc.exec_steps = a.exec;
  std::optional<policy::Checkpoint> ck;
  std::optional<policy::Policy> pol;
  std::optional<learn::PolicyController> ctl;
  if (!a.model.empty()) {
    ck.emplace(policy::load_checkpoint(a.model));
    pol.emplace(ck->make_policy());
    cfg.render = true;  // the same environment as `sieve eval`
    cfg.image_size = pol->config().image_size;
    cfg.lazy_images = true;
    if (a.exec < 1 || a.exec > pol->config().chunk)
      throw UsageError("--exec must be 1.." + std::to_string(pol->config().chunk));
    ctl.emplace(*pol, ck->tokenizer, rc);
  }
  sim::Env env(a.task, cfg);
  sim::EpisodeSpec spec;
  spec.task = a.task;
  spec.seed = a.seed;
  spec.perturb = cfg.perturb;
  env.reset(a.seed);
  if (ctl) ctl->begin(env, spec);
  sim::ExpertParams p{a.speed, a.smoothness};
  std::printf("# %s seed %llu: \"%s\"%s\n", a.task.c_str(), static_cast<unsigned long long>(a.seed),
              env.instruction().c_str(), ctl ? (" (policy " + a.model + ")").c_str() : "");
  std::printf("step,x,y,z,grip,ax,ay,az,ag,%sprogress,r_eff,r_safe,reward,success\n",
              ctl ? "phase,ex,ey,ez,eg," : "");
  while (!env.done()) {
    auto s = env.observation().state;
    int phase = env.expert_phase();
    auto expert = env.expert_action(p);
    auto act = ctl ? ctl->act(env, env.observation()) : expert;
    auto r = env.step(act);
    std::printf("%d,%.4f,%.4f,%.4f,%.3f,%.3f,%.3f,%.3f,%.2f,", env.steps(), s[0], s[1], s[2], s[3], act[0],
                act[1], act[2], act[3]);
    if (ctl)
      std::printf("%d,%.3f,%.3f,%.3f,%.2f,", phase, expert[0], expert[1], expert[2], expert[3]);
    std::printf("%.3f,%.3f,%.3f,%.3f,%d\n", r.progress, r.vec_reward[0], r.vec_reward[1], r.reward,
                r.success ? 1 : 0);
    if (a.contacts && env.steps() % 20 == 0) print_contacts(env);
  }
  std::printf("# %s after %d steps\n", env.succeeded() ? "success" : "failure", env.steps());
  if (a.contacts) {
    print_contacts(env);
    const mjModel* m = env.model();
    const mjData* d = env.data();
    for (int j = 0; j < m->njnt; ++j)
      std::printf("# joint %s qpos %.4f\n", mj_id2name(m, mjOBJ_JOINT, j), d->qpos[m->jnt_qposadr[j]]);
  }
  return env.succeeded() ? 0 : 3;
}

CommandRegistrar trace_reg("trace", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<TraceArgs>();
  auto* s = root.add_subcommand("trace", "print one episode (the expert's, or a policy's with --model) step by step as CSV");
  s->add_option("--task", a->task, "task name")->capture_default_str();
  s->add_option("--seed", a->seed, "initial-state seed")->capture_default_str();
  s->add_option("--perturb", a->perturb, "perturbation")->capture_default_str();
  s->add_option("--speed", a->speed, "expert speed (0,1]")->capture_default_str();
  s->add_option("--smoothness", a->smoothness, "expert smoothing")->capture_default_str();
  s->add_flag("--contacts", a->contacts, "print contacts every 20 steps, and the final joint positions");
  s->add_option("--model", a->model, "checkpoint: the policy acts, as `sieve eval` runs this seed, and each row "
                                     "adds the expert's phase and action in that state");
  s->add_option("--keep", a->keep, "keep ratio (with --model)")->capture_default_str();
  s->add_option("--preference", a->preference, "word or weights (with --model)")->capture_default_str();
  s->add_option("--exec", a->exec, "actions executed per predicted chunk (with --model)")->capture_default_str();
  return [a] { return run_trace(*a); };
});

}  // namespace
}  // namespace sieve::app
