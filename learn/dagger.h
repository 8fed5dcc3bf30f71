// Expert relabelling of the policy's own rollouts (DAgger, Ross et al. 2011) for stage I.
// Behaviour cloning only sees states the expert visits; a cloned policy drifts off them and
// has never been shown how to recover. Here the current policy drives (the expert's action
// is executed instead with probability beta per step), the scripted expert is queried at
// every visited state with the episode's preference style, and the episode is stored with
// the expert's actions as labels, so training can add it to the demonstrations.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "policy/policy.h"
#include "policy/tokenizer.h"
#include "sim/demos.h"

namespace sieve::learn {

struct DaggerRound {
  std::vector<std::string> tasks;
  int episodes_per_task = 10;
  double beta = 0.0;              // probability a step executes the expert's action
  double keep_lo = 0.25, keep_hi = 1.0;  // policy keep ratio, drawn per episode
  uint64_t seed = 3000000;        // episode i of task t uses seed + t * 1000 + i
  int workers = 2;
  int exec_steps = 2;
};

// Runs the round's episodes (training randomisation on, a preference w_eff ~ U(0, 1) per
// episode given to the policy and mapped to the expert's style) and returns them with the
// expert's labels as actions, successful or not, in task-then-seed order. on_episode (any
// thread, serialised) is called after each.
std::vector<sim::DemoEpisode> collect_dagger(const policy::Policy& pol, const policy::Tokenizer& tok,
                                             const DaggerRound& round,
                                             const std::function<void(bool success)>& on_episode = {});

}  // namespace sieve::learn
