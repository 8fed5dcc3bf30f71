// Stage I: behaviour cloning on expert demonstrations (MSE on the action chunk, as MO-VLA),
// with keep ratios drawn across the spectrum per sample so the pruner and the policy learn
// together, and each demonstration's expert style given as the preference input; optionally
// followed by rounds of expert relabelling of the policy's own rollouts (DaggerConfig).
// A run directory holds config.json, metrics.jsonl (one JSON object per logged step),
// last.ckpt (policy + AdamW state, written atomically every ckpt_every steps; a killed run
// resumes from it), final.ckpt and eval.json. A resumed run reproduces an uninterrupted one
// to float rounding (not bit for bit: Eigen's vectorised kernels round differently with the
// heap alignment of the buffers, which changes between processes).
#pragma once
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "policy/policy.h"

namespace sieve::learn {

// Rounds of expert relabelling after the demonstration steps (learn/dagger.h): before each
// round's steps the current policy collects episodes_per_task rollouts per task, labelled by
// the expert, which join the training data (saved as RUN_DIR/dagger/round_N.demo, so a resumed
// run reuses them). beta, the chance a rollout step executes the expert's action, falls
// linearly from beta to 0 over the rounds.
struct DaggerConfig {
  int rounds = 0;
  int episodes_per_task = 10;
  long steps_per_round = 1000;
  double beta = 0.3;
  uint64_t seed = 3000000;
};

struct BcConfig {
  std::string demos;  // folder of .demo files, or several separated by commas
  std::string init;   // optional checkpoint to start from (its model config is used)
  policy::PolicyConfig model;
  long steps = 3000;
  int batch = 32;
  double lr = 1e-3, min_lr = 5e-5;
  long warmup = 100;
  double weight_decay = 0.01;
  double grad_clip = 1.0;
  double keep_lo = 0.25, keep_hi = 1.0;
  double noise_sigma = 0.0;
  // Random-shift augmentation: each view of each sample is translated by up to this many
  // pixels in x and y (edges replicated), as DrQ and Diffusion Policy do. 0: off.
  int shift_pixels = 0;
  // Exponential moving average of the weights (Polyak averaging, as Diffusion Policy's EMA):
  // after each step ema = d ema + (1 - d) w with d = min(ema_decay, (1 + t) / (10 + t)) at
  // step t of the run. final.ckpt then holds the average and final_raw.ckpt the last
  // iterate; the average resumes from last.ckpt with the rest. 0: off.
  double ema_decay = 0.0;
  // Where each sample's preference input comes from. "demo": the demonstration's expert style
  // (the shipped recipe). "random": w_eff ~ U(0, 1) per sample, independent of what the
  // demonstration does, so the head learns to ignore it: MO-VLA's preference-blind stage I,
  // the start of stage II's setting A.
  std::string preference = "demo";
  // Weight of the auxiliary goal loss (> 0 gives the policy a goal head, PolicyConfig::
  // goal_head, kept by a checkpoint without one): the head regresses from z where each
  // sample's demonstration ends, in decimetres, mean squared over xyz and the batch's
  // successful episodes. Every step of every demonstration then asks the backbone where the
  // instruction points, also where the action labels alone do not (the goal scene's two
  // buttons: the same pixels, the same first moves, only the words differ). 0: off.
  double aux_goal = 0.0;
  // Probability that a sample's proprioceptive state (hand xyz, gripper) is zeroed. The state
  // is a shortcut BC falls into ("copycat" or causal confusion, de Haan et al. 2019): once the
  // hand has moved, its x says which way to keep going, so the first steps, where only the
  // pixels and the words say it, are the few samples that the loss can average away. Dropping
  // the state makes every sample ask the views. 0: off.
  double state_dropout = 0.0;
  // Each step's batch splits into this many parts (at most the batch), forward and backward
  // run on each alone and their gradients are summed in part order (Activations::
  // batch_parts). The bytes of a run depend on this number, not on the cores of the machine;
  // 2 is the shipped recipe's. Under mpirun part p runs on rank p % ranks and the run ends
  // with the same bytes as one process on any number of ranks (ranks beyond batch_parts
  // wait).
  int batch_parts = 2;
  int log_every = 25;
  int ckpt_every = 200;
  int eval_episodes = 10;   // per task at the end (keep 0.5, balanced preference); 0: skip
  double eval_keep = 0.5;
  int workers = 2;
  uint64_t seed = 1;
  DaggerConfig dagger;

  long total_steps() const { return steps + dagger.rounds * dagger.steps_per_round; }
  static BcConfig from_json(const nlohmann::json& j);
  nlohmann::json to_json() const;
};

// Thrown when a run stops at `stop_at` on purpose (last.ckpt saved; run again to resume).
struct TrainingStopped : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Trains (or resumes) into run_dir. Returns the path of the final checkpoint. With
// stop_at > 0 the run saves last.ckpt at that step and throws TrainingStopped (a planned
// interruption: sessions with a time limit, resume tests).
std::string train_bc(const BcConfig& cfg, const std::string& run_dir, bool quiet = false,
                     long stop_at = -1);

}  // namespace sieve::learn
