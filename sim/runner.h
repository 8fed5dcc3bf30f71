// Runs many episodes on N worker threads. Each worker owns its Envs (MuJoCo data and an
// OSMesa context are thread-affine) and its own Controller, made by the factory on that
// thread. Results come back in the order of the specs, whatever the thread count, and are
// identical for any thread count (every episode is seeded by its spec alone).
#pragma once
#include <array>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "sim/demos.h"
#include "sim/env.h"

namespace sieve::sim {

struct EpisodeSpec {
  std::string task;
  uint64_t seed = 0;
  int instruction = -1;  // -1: canonical (or random paraphrase under train_randomize)
  Perturbation perturb;
  bool train_randomize = false;
  ExpertParams expert;  // used by ExpertController; recorded in traces
  // Noise injected into the executed motion (DART, Laskey et al. 2017): the env steps with
  // a + n on xyz, n an AR(1) process with stationary std `exec_noise` and correlation
  // `exec_noise_rho` per step, seeded by the spec's seed; the trace records the clean a.
  // Demonstrations recorded this way show the expert correcting from states off its own
  // path, which a cloned policy will visit. 0 (the default) executes a unchanged.
  double exec_noise = 0.0;
  double exec_noise_rho = 0.7;
  // A detour (also recorded with clean labels): for the first `detour_steps` steps the executed
  // motion is the expert's mirrored left-right (x negated, before any noise), so the arm heads
  // for the mirror image of its target (in the goal scene: the other button or block) and the
  // labels show the expert turning back. 0 (the default): none.
  int detour_steps = 0;
  // A recorded episode keeps only its first `record_steps` steps (0: all): the episode runs to
  // its end and its success is the whole episode's, but the trace is its opening. Many short
  // openings show many layouts where the first moves decide (which button the words name).
  int record_steps = 0;
};

struct EpisodeResult {
  EpisodeSpec spec;
  std::string instruction;
  bool success = false;
  int length = 0;
  std::array<double, kNumObjectives> returns{};  // undiscounted efficiency, safety
  double reward_sum = 0;                         // shaped scalar
  DemoEpisode trace;                             // filled when RunOptions::record
};

// Chooses actions for one worker's episodes. Thread-affine (one per worker).
class Controller {
 public:
  virtual ~Controller() = default;
  // Called after reset, before the first act().
  virtual void begin(Env& env, const EpisodeSpec& spec) {}
  // obs holds this step's state. The runner's envs render lazily, so obs.images is false
  // unless the step is recorded: a controller that looks at the frames calls
  // env.observe_images(), which renders them once.
  virtual Action act(Env& env, const Observation& obs) = 0;
};
using ControllerFactory = std::function<std::unique_ptr<Controller>()>;

// The scripted expert with the spec's speed/smoothness knob.
class ExpertController : public Controller {
 public:
  void begin(Env& env, const EpisodeSpec& spec) override { params_ = spec.expert; }
  Action act(Env& env, const Observation&) override { return env.expert_action(params_); }

 private:
  ExpertParams params_;
};

struct RunOptions {
  int workers = 1;
  int image_size = 64;
  bool render = true;
  // Frames rendered only when a controller asks (Env::observe_images) or the step is
  // recorded; false renders every step, as a benchmark of rendering needs.
  bool lazy_images = true;
  bool record = false;  // keep every step's observation, action and rewards in trace
  // Called once per finished episode, serialised by the runner (any thread). The callback
  // may move the trace out (e.g. to write it to disk): the runner does not read it again.
  std::function<void(EpisodeResult&)> on_episode;
};

// Runs every spec; rethrows the first worker exception after stopping the others.
std::vector<EpisodeResult> run_episodes(const std::vector<EpisodeSpec>& specs,
                                        const ControllerFactory& make_controller,
                                        const RunOptions& opt);

// The scripted expert's episodes (demonstrations): as run_episodes with ExpertController, but
// with several workers on worker processes (common/worker_pool.h), each rendering in process;
// results, traces included, are the same for any worker count.
std::vector<EpisodeResult> run_expert_episodes(const std::vector<EpisodeSpec>& specs, const RunOptions& opt);

// Runs one episode on the calling thread with an existing Env.
EpisodeResult run_episode(Env& env, Controller& ctl, const EpisodeSpec& spec, bool record);

}  // namespace sieve::sim
