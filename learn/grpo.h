// Pruning-aware GRPO (PARL-VLA): groups of stochastic rollouts per (task, initial state),
// group-relative advantages of the success reward, the asymmetric clipped surrogate over the
// action chunk, dynamic filtering of all-success / all-failure groups, and — the point of the
// method — each decision's pruning configuration (k, noise seed) recorded in the trajectory
// and replayed when log-probabilities are recomputed at update time. The keep-ratio
// curriculum moves from [0.75, 1] to [0.5, 0.75] to [0.25, 0.5] over 0-10% / 10-20% / rest
// of training. Ablations: full tokens at update, a mismatched budget at update, and fixed-
// budget training. Metrics per iteration go to metrics.jsonl (approximate KL, clip fraction).
#pragma once
#include <nlohmann/json.hpp>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sieve::learn {

enum class UpdateMode { kReplay, kFullTokens, kMismatch };

struct GrpoConfig {
  std::string init;                 // checkpoint to start from (stage I)
  std::vector<std::string> tasks;   // tasks to train on (default: every task)
  int iterations = 20;
  int groups_per_iter = 4;
  int group_size = 8;
  int minibatch = 64;
  // Each minibatch's parts (learn/bc.h's batch_parts): the update's bits depend on this, not on
  // the cores; under mpirun part p runs on rank p % ranks.
  int batch_parts = 2;
  int epochs = 1;                   // passes over each iteration's data
  double lr = 2e-5;
  double clip_low = 0.2, clip_high = 0.28;
  double grad_clip = 1.0;
  double noise_sigma = 0.1;         // pruner score perturbation U(-s/2, s/2) in rollouts
  bool dynamic_filter = true;
  UpdateMode update = UpdateMode::kReplay;
  double fixed_keep = -1;           // > 0: fixed-budget training at this keep ratio
  // Which tasks the groups of an iteration come from. "round_robin": every task in turn.
  // "adaptive": distinct tasks drawn with weight p (1 - p) + 0.02, p being a running estimate
  // of the task's rollout success (0.5 until seen), so rollouts go where groups are mixed and
  // dynamic filtering keeps them, and a solved task is still revisited now and then.
  std::string task_sampling = "round_robin";
  // Sets the head's log std (the rollouts' sampling noise, pre-tanh) when a run starts; absent:
  // the checkpoint's own (-1 from BC, sigma 0.37, which fails many episodes the mean action wins).
  std::optional<double> init_log_std;
  int snapshot_every = 0;           // > 0: also keep iter_N.ckpt every N iterations
  int workers = 2;
  uint64_t seed = 7;

  static GrpoConfig from_json(const nlohmann::json& j);
  nlohmann::json to_json() const;
  // The keep-ratio range of the curriculum at training progress in [0, 1].
  std::pair<double, double> keep_range(double progress) const;
};

// Chooses the task of each group in an iteration (GrpoConfig::task_sampling).
class TaskSampler {
 public:
  TaskSampler(std::vector<std::string> tasks, bool adaptive, uint64_t seed);
  // The tasks of iteration `iteration`'s groups. Adaptive: distinct while tasks remain.
  std::vector<std::string> pick(long iteration, int groups) const;
  // A group of `task` finished with this mean reward: p <- (p + mean) / 2, from 0.5.
  void observe(const std::string& task, double group_mean);
  double success(const std::string& task) const { return p_.at(task); }
  double weight(const std::string& task) const;
  // The running estimates, logged each iteration and read back on resume.
  nlohmann::json to_json() const;
  void restore(const nlohmann::json& j);

 private:
  std::vector<std::string> tasks_;
  bool adaptive_;
  uint64_t seed_;
  std::map<std::string, double> p_;
};

// Trains (or resumes) into run_dir; returns the final checkpoint's path. stop_at as train_bc.
std::string train_grpo(const GrpoConfig& cfg, const std::string& run_dir, bool quiet = false,
                       long stop_at = -1);

}  // namespace sieve::learn
