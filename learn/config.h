// JSON forms of the model and training configurations (run directories keep config.json).
#pragma once
#include <nlohmann/json.hpp>

#include "policy/policy.h"

namespace sieve::learn {

// Every PolicyConfig field; missing keys keep their defaults, unknown keys are an error
// (std::invalid_argument naming the key) so a typo never silently changes a run.
policy::PolicyConfig policy_config_from_json(const nlohmann::json& j);
nlohmann::json policy_config_to_json(const policy::PolicyConfig& c);

// Throws std::invalid_argument naming the first key of j not in `allowed`.
void check_keys(const nlohmann::json& j, const std::vector<std::string>& allowed, const char* what);

}  // namespace sieve::learn
