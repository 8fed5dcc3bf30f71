// A training run's directory: config.json, metrics.jsonl and last.ckpt (policy weights and
// AdamW moments, written atomically), so a killed run resumes where it last saved.
#pragma once
#include <nlohmann/json.hpp>
#include <string>

#include "policy/checkpoint.h"
#include "policy/optim.h"
#include "policy/policy.h"
#include "policy/tokenizer.h"

namespace sieve::learn {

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
