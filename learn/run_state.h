// A training run's directory: config.json, metrics.jsonl and last.ckpt (policy weights and
// AdamW moments, written atomically), so a killed run resumes where it last saved. Under
// mpirun every rank holds the same state and rank 0 alone writes (common/ranks.h).
#pragma once
#include <nlohmann/json.hpp>
#include <string>

#include "policy/checkpoint.h"
#include "policy/optim.h"
#include "policy/policy.h"
#include "policy/tokenizer.h"

namespace sieve::learn {

// The tensor `name` of group g, found by name; std::runtime_error naming `what`, the group and
// the tensor when g lacks it.
const policy::NamedTensor& find_tensor(const policy::TensorGroup& g, const std::string& name, const std::string& what);
// Appends an optimiser's state to `out` as <prefix>m, <prefix>v (one float per parameter) and
// <prefix>steps (one step count per slice), in that order.
void append_adamw(const std::string& prefix, policy::AdamW& opt, std::vector<policy::NamedTensor>& out);
// Restores an optimiser's state from the tensors <prefix>m, <prefix>v and <prefix>steps of g,
// found by name; std::runtime_error naming `what` when one is missing or has another size.
void restore_adamw(const policy::TensorGroup& g, const std::string& prefix, policy::AdamW& opt, const std::string& what);

class RunState {
 public:
  // Writes config.json, or checks that an existing one matches (a resumed run must use the
  // same configuration; std::runtime_error otherwise).
  RunState(std::string dir, const nlohmann::json& config);
  // Loads last.ckpt if present into policy and optimiser; returns the step to start from
  // (0 for a fresh run). Drops metrics logged after that step.
  // extra (optional) receives the checkpoint's other tensor groups (critics and the like).
  long resume(policy::Policy& p, policy::AdamW& opt, std::vector<policy::TensorGroup>* extra = nullptr);
  // Appends one JSON line to metrics.jsonl (flushed).
  void log(const nlohmann::json& row);
  // Saves last.ckpt atomically.
  void save(const policy::Policy& p, policy::AdamW& opt, const policy::Tokenizer& tok, long step,
            const std::vector<policy::TensorGroup>& extra = {});
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
};

}  // namespace sieve::learn
