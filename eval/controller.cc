// The policy as a simulator controller: observations to batches, chunks executed. See controller.h.
#include "eval/controller.h"

#include <algorithm>
#include <stdexcept>

namespace sieve::eval {

void observation_to_batch(const sim::Observation& obs, const std::vector<int32_t>& tokens,
                          std::array<float, 2> pref, const policy::PruneConfig& prune,
                          policy::PolicyBatch& b) {
  if (!obs.images)
    throw std::logic_error("observation without this step's frames: call Env::observe_images() first");
  b.batch = 1;
  b.images_f.clear();
  b.images_u8.resize(obs.front.size() + obs.wrist.size());
  std::copy(obs.front.begin(), obs.front.end(), b.images_u8.begin());
  std::copy(obs.wrist.begin(), obs.wrist.end(), b.images_u8.begin() + obs.front.size());
  b.tokens.assign(1, tokens);
  b.state.assign(obs.state.begin(), obs.state.end());
  b.pref.assign(pref.begin(), pref.end());
  b.prune.assign(1, prune);
}

PolicyController::PolicyController(const policy::Policy& p, const policy::Tokenizer& tok,
                                   PolicyRunConfig cfg)
    : policy_(p), tok_(tok), cfg_(cfg) {
  if (cfg_.exec_steps < 1 || cfg_.exec_steps > p.config().chunk)
    throw std::invalid_argument("exec_steps must be 1.." + std::to_string(p.config().chunk));
}

void PolicyController::begin(sim::Env& env, const sim::EpisodeSpec&) {
  queue_.clear();
  tokens_ = tok_.encode(env.instruction(), policy_.config().max_instr_len);
  kept_sum_ = 0;
  forwards_ = 0;
}

sim::Action PolicyController::act(sim::Env& env, const sim::Observation&) {
  if (queue_.empty()) {
    const sim::Observation& obs = env.observe_images();
    policy::PruneConfig pc;
    pc.keep_ratio = cfg_.keep_ratio;
    pc.k = cfg_.keep_tokens;
    pc.ranking = cfg_.ranking;
    observation_to_batch(obs, tokens_, cfg_.preference, pc, batch_);
    auto out = policy_.forward(batch_, act_);
    const int A = policy_.config().action_dim;
    for (int h = 0; h < cfg_.exec_steps; ++h) {
      sim::Action a{};
      for (int k = 0; k < A && k < 4; ++k) a[k] = out.mean[h * A + k];
      queue_.push_back(a);
    }
    kept_sum_ += static_cast<double>(out.kept[0].size());
    last_kept_.assign(out.kept[0].begin(), out.kept[0].end());
    ++forwards_;
  }
  sim::Action a = queue_.front();
  queue_.pop_front();
  return a;
}

}  // namespace sieve::eval
