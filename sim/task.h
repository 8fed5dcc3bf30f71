// A benchmark task: its scene, instructions, initial-state distribution, success rule,
// progress measure and scripted expert. Tasks of one suite can share a scene (goal suite).
// A Task instance is bound to one model (ids cached by bind()); make one per Env with
// make_task(). Task methods read the model and data but never step them.
#pragma once
#include <mujoco/mujoco.h>

#include <array>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace sieve::sim {

using Vec3 = std::array<double, 3>;
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a[0], s * a[1], s * a[2]}; }
inline double norm(Vec3 a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }
inline double norm_xy(Vec3 a) { return std::sqrt(a[0] * a[0] + a[1] * a[1]); }

// Action: (dx, dy, dz, grip) in [-1, 1]; xyz moves the gripper by at most 1 cm per step,
// grip +1 closes the fingers, -1 opens them.
using Action = std::array<float, 4>;

using Rng = std::mt19937_64;

// The expert's speed/smoothness knob.
struct ExpertParams {
  double speed = 1.0;       // max |xyz| action, (0, 1]; lower = slower, lower energy
  double smoothness = 0.0;  // [0, 0.95): exponential smoothing of the xyz command
};

// The expert style that demonstrates a preference w = (w_eff, 1 - w_eff): efficiency-minded
// styles move fast and unsmoothed, safety-minded ones slow and smooth.
//   speed = 0.35 + 0.65 w_eff,  smoothness = 0.6 (1 - w_eff)
ExpertParams expert_style(double w_eff);
// The w_eff an ExpertParams of expert_style() demonstrates (inverse of the speed mapping).
double style_preference(const ExpertParams& p);

// Per-episode scratch state of a scripted expert.
struct ExpertMemory {
  int phase = 0;
  int counter = 0;
  Action prev{0, 0, 0, 0};
};

// Read-only view the expert uses: the tool centre point, gripper opening, model and data.
struct ExpertView {
  const mjModel* m;
  const mjData* d;
  Vec3 tcp;
  double gripper_opening;  // 1 open .. 0 closed
};

class Task {
 public:
  virtual ~Task() = default;
  virtual std::string name() const = 0;
  virtual std::string suite() const = 0;
  // Scene path relative to sim/scenes/.
  virtual std::string scene() const = 0;
  // instructions()[0] is canonical; the others are paraphrases used in training.
  virtual std::vector<std::string> instructions() const = 0;
  // Step limit of an episode; an episode also ends at success.
  virtual int horizon() const { return 150; }
  // Initial tool centre point of the gripper.
  virtual Vec3 hand_init() const { return {0.0, 0.45, 0.2}; }
  // Looks up the ids this task needs; throws MujocoError if the scene lacks one.
  virtual void bind(const mjModel* m) = 0;
  // Sets the initial object state (model body positions and/or qpos). With layout_shift > 0
  // positions are drawn outside the training range by up to layout_shift metres.
  virtual void reset(mjModel* m, mjData* d, Rng& rng, double layout_shift) const = 0;
  // Task progress in [0, 1] (1 = the success threshold reached).
  virtual double progress(const mjModel* m, const mjData* d) const = 0;
  virtual bool success(const mjModel* m, const mjData* d) const = 0;
  // The point the gripper must reach first (for the shaped reward's reaching term).
  virtual Vec3 reach_point(const mjModel* m, const mjData* d) const = 0;
  // One expert action: a hover -> descend -> act state machine on privileged state.
  // The Env applies the speed/smoothness knob afterwards.
  virtual Action expert(const ExpertView& v, ExpertMemory& mem) const = 0;
};

// Suites and task names, in a fixed order.
const std::vector<std::string>& suite_names();  // "mw8", "goal"
const std::vector<std::string>& task_names(const std::string& suite);
const std::vector<std::string>& all_task_names();
// Task names of a suite, or {name} for a task, or every task for "all"; a
// comma-separated list of these gives their union in order of first mention
// ("hammer,goal" = hammer then the goal suite). Throws std::invalid_argument
// listing the valid names for anything else, including an empty item.
std::vector<std::string> resolve_tasks(const std::string& suites_or_tasks);

// Creates a fresh task. Throws std::invalid_argument listing the valid names.
std::unique_ptr<Task> make_task(const std::string& name);

// Helpers for task code.
Vec3 site_pos(const mjData* d, int site);
Vec3 body_pos(const mjData* d, int body);
// proportional move toward target, p * (target - from), per axis.
inline Vec3 toward(Vec3 from, Vec3 to, double p) { return p * (to - from); }
inline double uniform(Rng& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}
// Samples in [lo, hi] when shift == 0, else in the band of width `shift` just outside it
// (below lo or above hi, chosen at random) — for out-of-range layouts.
double sample_range(Rng& rng, double lo, double hi, double shift);

}  // namespace sieve::sim
