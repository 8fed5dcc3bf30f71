// `sieve trace`: runs the scripted expert on one episode and prints each step as CSV
// (state, action, progress, rewards) — for inspecting tasks and experts.
#include <cstdio>

#include "app/cli.h"
#include "sim/env.h"

namespace sieve::app {
namespace {

struct TraceArgs {
  std::string task = "button-press", perturb = "none";
  uint64_t seed = 0;
  double speed = 1.0, smoothness = 0.0;
  bool contacts = false;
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
  try {
    cfg.perturb = sim::Perturbation::parse(a.perturb);
    sim::resolve_tasks(a.task);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  sim::Env env(a.task, cfg);
  env.reset(a.seed);
  sim::ExpertParams p{a.speed, a.smoothness};
  std::printf("# %s seed %llu: \"%s\"\n", a.task.c_str(), static_cast<unsigned long long>(a.seed),
              env.instruction().c_str());
  std::printf("step,x,y,z,grip,ax,ay,az,ag,progress,r_eff,r_safe,reward,success\n");
  while (!env.done()) {
    auto s = env.observation().state;
    auto act = env.expert_action(p);
    auto r = env.step(act);
    std::printf("%d,%.4f,%.4f,%.4f,%.3f,%.3f,%.3f,%.3f,%.2f,%.3f,%.3f,%.3f,%.3f,%d\n", env.steps(),
                s[0], s[1], s[2], s[3], act[0], act[1], act[2], act[3], r.progress, r.vec_reward[0],
                r.vec_reward[1], r.reward, r.success ? 1 : 0);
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
  auto* s = root.add_subcommand("trace", "print one expert episode step by step as CSV");
  s->add_option("--task", a->task, "task name")->capture_default_str();
  s->add_option("--seed", a->seed, "initial-state seed")->capture_default_str();
  s->add_option("--perturb", a->perturb, "perturbation")->capture_default_str();
  s->add_option("--speed", a->speed, "expert speed (0,1]")->capture_default_str();
  s->add_option("--smoothness", a->smoothness, "expert smoothing")->capture_default_str();
  s->add_flag("--contacts", a->contacts, "print contacts every 20 steps, and the final joint positions");
  return [a] { return run_trace(*a); };
});

}  // namespace
}  // namespace sieve::app
