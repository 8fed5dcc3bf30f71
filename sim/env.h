// One task's simulation episode: reset from a seed, step with (dx, dy, dz, grip), observe
// front and wrist RGB plus the end-effector state, and score with the success flag, a shaped
// scalar reward and MO-VLA's two-objective reward (efficiency, safety). See docs/benchmark.md
// for the formulas. An Env owns its model, data and renderer and is thread-affine: create,
// use and destroy it on one thread. Everything is seeded: the same task, seed, perturbation
// and actions give bit-identical pixels and states on any thread.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sim/mujoco_util.h"
#include "sim/perturb.h"
#include "sim/render.h"
#include "sim/task.h"

namespace sieve::sim {

constexpr double kActionScale = 0.01;  // metres per step at |a| = 1
constexpr int kFrameSkip = 5;          // physics steps per env step (dt 0.0025 s)
constexpr int kStateDim = 4;           // tcp xyz + gripper opening
constexpr int kActionDim = 4;
constexpr int kNumObjectives = 2;      // efficiency, safety

struct EnvConfig {
  int image_size = 64;           // square frames for both cameras
  bool render = true;            // false: state-only (images left empty)
  // true: reset() and step() update the state only, and the frames are rendered when
  // observe_images() asks for them. A policy that plans a chunk and executes two of its
  // actions looks at every second frame, and rendering is most of a step's cost.
  bool lazy_images = false;
  bool train_randomize = false;  // training randomisation (distinct from perturbations)
  Perturbation perturb;          // evaluation perturbation
};

struct Observation {
  int size = 0;
  std::vector<uint8_t> front;  // size*size*3 RGB, top row first
  std::vector<uint8_t> wrist;
  std::array<float, kStateDim> state{};  // tcp x, y, z (m), gripper opening (1 open)
  bool images = false;  // front and wrist hold this step's frames (not stale or empty)
};

struct StepResult {
  double reward = 0;                               // shaped scalar in [0, 10]
  std::array<double, kNumObjectives> vec_reward{};  // efficiency, safety
  bool success = false;    // success at this step
  bool done = false;       // success or horizon reached
  double progress = 0;     // task progress in [0, 1]
};

class Env {
 public:
  // Loads the task's scene (sim/scenes/...). Throws std::invalid_argument for an unknown
  // task, MujocoError if the scene fails to compile.
  Env(const std::string& task, EnvConfig cfg);
  ~Env();

  // Starts an episode. instruction: index into task().instructions(), or -1 for the
  // canonical one (or a random paraphrase under train_randomize).
  const Observation& reset(uint64_t seed, int instruction = -1);
  // Advances one step. Throws std::invalid_argument for a non-finite action and
  // std::logic_error after the episode is done.
  StepResult step(const Action& a);

  // Expert action for the current state with the speed/smoothness knob applied.
  Action expert_action(const ExpertParams& p);
  // The phase the expert's state machine is in (task-specific; 0 at reset). Tracked by
  // expert_action(), so it follows whoever acts as long as expert_action() is asked each step.
  int expert_phase() const { return expert_mem_.phase; }

  const Observation& observation() const { return obs_; }
  // The observation with this step's frames, rendering them now if they are stale (lazy
  // images). Without rendering (render = false) the images stay empty and `images` false.
  const Observation& observe_images();
  // Observation frame pairs rendered since construction (render_camera not counted).
  long frames_rendered() const { return frames_rendered_; }
  const Task& task() const { return *task_; }
  const std::string& instruction() const { return instruction_; }
  const EnvConfig& config() const { return cfg_; }
  int steps() const { return t_; }
  int horizon() const { return task_->horizon(); }
  bool done() const { return done_; }
  bool succeeded() const { return succeeded_; }
  Vec3 tcp() const;

  // Renders a camera ("front" or "wrist") at any size up to 512 (for videos, contact sheets).
  std::vector<uint8_t> render_camera(const std::string& camera, int size);

  mjModel* model() { return model_.get(); }
  mjData* data() { return data_.get(); }
  const mjModel* model() const { return model_.get(); }
  const mjData* data() const { return data_.get(); }

  // Full physics state (time, qpos, qvel, act, mocap) for determinism checks.
  std::vector<double> physics_state() const;

 private:
  void apply_visual_randomization(Rng& rng);
  void observe();
  void render_images();
  double potential() const;

  std::unique_ptr<Task> task_;
  EnvConfig cfg_;
  ModelPtr model_, pristine_;
  DataPtr data_;
  std::unique_ptr<Renderer> renderer_;
  int cam_front_ = -1, cam_wrist_ = -1, mocap_body_ = -1, tcp_site_ = -1;
  int finger_l_qpos_ = -1, finger_r_qpos_ = -1, hand_qpos_ = -1, hand_qvel_ = -1;
  Vec3 tcp_offset_{};  // tcp - mocap position when welded
  Observation obs_;
  std::string instruction_;
  int t_ = 0;
  long frames_rendered_ = 0;
  bool done_ = false, succeeded_ = false;
  double phi_prev_ = 0, reach_d0_ = 1;
  Action a1_{}, a2_{};  // previous two actions (for jerk)
  ExpertMemory expert_mem_;
};

// Gripper opening from the two finger joints: 1 fully open, 0 fully closed.
double gripper_opening(const mjModel* m, const mjData* d);

}  // namespace sieve::sim
