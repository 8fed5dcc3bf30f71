// Runs a policy in the simulator: a sim::Controller that turns observations into policy
// batches, predicts an action chunk and executes its first `exec_steps` actions before
// predicting again (receding horizon). One per worker thread; the Policy it reads is shared
// (PolicyT::forward is const) and must outlive it.
#pragma once
#include <array>
#include <deque>

#include "policy/policy.h"
#include "policy/tokenizer.h"
#include "sim/runner.h"

namespace sieve::eval {

struct PolicyRunConfig {
  double keep_ratio = 1.0;
  int keep_tokens = -1;  // >= 0 overrides keep_ratio
  policy::Ranking ranking = policy::Ranking::kLearned;
  std::array<float, 2> preference{0.5f, 0.5f};
  int exec_steps = 2;  // actions of each chunk executed before re-planning (1..H)
};

class PolicyController : public sim::Controller {
 public:
  PolicyController(const policy::Policy& p, const policy::Tokenizer& tok, PolicyRunConfig cfg);
  void begin(sim::Env& env, const sim::EpisodeSpec& spec) override;
  sim::Action act(sim::Env& env, const sim::Observation& obs) override;
  // Mean number of visual tokens kept per forward in the current episode.
  double mean_kept() const { return forwards_ ? kept_sum_ / forwards_ : 0.0; }
  void set_config(const PolicyRunConfig& c) { cfg_ = c; }
  // Visual tokens kept by the latest forward (ascending indices over both views).
  const std::vector<int>& last_kept() const { return last_kept_; }

 private:
  const policy::Policy& policy_;
  const policy::Tokenizer& tok_;
  PolicyRunConfig cfg_;
  policy::Activations<float> act_;
  policy::PolicyBatch batch_;
  std::deque<sim::Action> queue_;
  std::vector<int32_t> tokens_;
  std::vector<int> last_kept_;
  double kept_sum_ = 0;
  int forwards_ = 0;
};

// Fills a B=1 policy batch from an observation (images front then wrist).
void observation_to_batch(const sim::Observation& obs, const std::vector<int32_t>& tokens,
                          std::array<float, 2> pref, const policy::PruneConfig& prune,
                          policy::PolicyBatch& b);

}  // namespace sieve::eval
