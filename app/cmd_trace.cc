// `sieve trace`: runs the scripted expert on one episode and prints each step as CSV
// (state, action, progress, rewards) — for inspecting tasks and experts. With --model the
// policy acts instead, exactly as `sieve eval` runs that seed, and each row also shows the
// expert's phase and the action it would take in that state: where a failed evaluation
// episode left the expert's plan. --frames DIR writes what the policy saw at every
// --frame-every'th step (DIR/step_NNNN.png, NNNN the CSV row of that state): both views at
// the policy's resolution, enlarged, with the patches its latest plan kept outlined and the
// dropped ones dimmed.
#include <cstdio>
#include <filesystem>
#include <optional>
#include <opencv2/imgproc.hpp>

#include "app/cli.h"
#include "common/files.h"
#include "eval/controller.h"
#include "eval/grid_spec.h"
#include "image/overlay.h"
#include "image/png.h"
#include "policy/checkpoint.h"
#include "sim/env.h"

namespace sieve::app {
namespace {

struct TraceArgs {
  std::string task = "button-press", perturb = "none";
  uint64_t seed = 0;
  // unset: 1 and 0, or with --model the expert style that demonstrates --preference (the
  // style its demonstrations were recorded in), so the expert columns are what the policy
  // was taught to do there
  std::optional<double> speed, smoothness;
  bool contacts = false;
  std::string model, preference = "balanced";
  double keep = 0.5;
  int exec = 2;
  std::string frames;
  int frame_every = 5, frame_scale = 4;
};

// Both views as the policy sees them (rendered at its image size), enlarged `scale` times
// without smoothing, with the kept patches outlined and the dropped ones dimmed, side by
// side with a 4-pixel gap; written as DIR/step_NNNN.png.
void write_frame(sim::Env& env, const policy::PolicyConfig& pc, const std::vector<int>& kept, int scale,
                 const std::string& path) {
  const int S = pc.image_size;
  auto front = env.render_camera("front", S), wrist = env.render_camera("wrist", S);
  image::write_png(path, image::kept_patch_canvas({front.data(), wrist.data()}, S, scale, pc.patches_per_side(), &kept));
}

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
  eval::PolicyRunConfig rc;
  try {
    cfg.perturb = sim::Perturbation::parse(a.perturb);
    sim::resolve_tasks(a.task);
    rc.preference = eval::parse_preference_item(a.preference).w;
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (!(a.keep > 0 && a.keep <= 1)) throw UsageError("--keep must lie in (0, 1]");
  if (a.speed && !(*a.speed > 0 && *a.speed <= 1)) throw UsageError("--speed must lie in (0, 1]");
  if (a.smoothness && !(*a.smoothness >= 0 && *a.smoothness < 0.95)) throw UsageError("--smoothness must lie in [0, 0.95)");
  if (!a.frames.empty() && a.model.empty()) throw UsageError("--frames needs --model (the frames show what the policy kept)");
  if (a.frame_every < 1) throw UsageError("--frame-every must be >= 1");
  if (a.frame_scale < 1 || a.frame_scale > 16) throw UsageError("--frame-scale must be 1..16");
  rc.keep_ratio = a.keep;
  rc.exec_steps = a.exec;
  std::optional<policy::Checkpoint> ck;
  std::optional<policy::Policy> pol;
  std::optional<eval::PolicyController> ctl;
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
  if (!a.frames.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(a.frames, ec);
    if (ec || !std::filesystem::is_directory(a.frames))
      throw UsageError("--frames: cannot create the folder '" + a.frames + "'");
  }
  sim::Env env(a.task, cfg);
  sim::EpisodeSpec spec;
  spec.task = a.task;
  spec.seed = a.seed;
  spec.perturb = cfg.perturb;
  env.reset(a.seed);
  if (ctl) ctl->begin(env, spec);
  sim::ExpertParams p = ctl ? sim::expert_style(rc.preference[0]) : sim::ExpertParams{};
  if (a.speed) p.speed = *a.speed;
  if (a.smoothness) p.smoothness = *a.smoothness;
  char style[96];
  std::snprintf(style, sizeof style, "speed %.3f, smoothness %.2f", p.speed, p.smoothness);
  std::printf("# %s seed %llu: \"%s\" (%s%s)\n", a.task.c_str(), static_cast<unsigned long long>(a.seed),
              env.instruction().c_str(), ctl ? ("policy " + a.model + "; expert columns: ").c_str() : "expert ", style);
  std::printf("step,x,y,z,grip,ax,ay,az,ag,%sprogress,r_eff,r_safe,reward,success\n",
              ctl ? "phase,ex,ey,ez,eg," : "");
  int frames_written = 0;
  while (!env.done()) {
    auto s = env.observation().state;
    int phase = env.expert_phase();
    auto expert = env.expert_action(p);
    auto act = ctl ? ctl->act(env, env.observation()) : expert;
    if (!a.frames.empty() && env.steps() % a.frame_every == 0) {
      char name[32];  // named as the CSV row that shows this state
      std::snprintf(name, sizeof name, "/step_%04d.png", env.steps() + 1);
      write_frame(env, pol->config(), ctl->last_kept(), a.frame_scale, a.frames + name);
      ++frames_written;
    }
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
  if (!a.frames.empty()) std::printf("# wrote %d frames to %s\n", frames_written, a.frames.c_str());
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
  s->add_option("--seed", a->seed, "initial-state seed")
      ->check(kNonNegativeInteger)
      ->capture_default_str();
  s->add_option("--perturb", a->perturb, "perturbation")->capture_default_str();
  s->add_option("--speed", a->speed, "expert speed (0,1]; default 1, or with --model the style that demonstrates --preference");
  s->add_option("--smoothness", a->smoothness, "expert smoothing [0,0.95); default 0, or with --model as --speed");
  s->add_flag("--contacts", a->contacts, "print contacts every 20 steps, and the final joint positions");
  s->add_option("--model", a->model, "checkpoint: the policy acts, as `sieve eval` runs this seed, and each row "
                                     "adds the expert's phase and action in that state");
  s->add_option("--keep", a->keep, "keep ratio (with --model)")->capture_default_str();
  s->add_option("--preference", a->preference, "word or weights (with --model)")->capture_default_str();
  s->add_option("--exec", a->exec, "actions executed per predicted chunk (with --model)")->capture_default_str();
  s->add_option("--frames", a->frames, "write what the policy saw, with its kept patches, as DIR/step_NNNN.png (with --model)");
  s->add_option("--frame-every", a->frame_every, "one frame every N steps (with --frames)")->capture_default_str();
  s->add_option("--frame-scale", a->frame_scale, "enlarge the policy's views N times (with --frames)")->capture_default_str();
  return [a] { return run_trace(*a); };
});

}  // namespace
}  // namespace sieve::app
