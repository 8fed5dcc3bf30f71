// JSON forms of the model and training configurations (run directories keep config.json).
#pragma once
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "policy/policy.h"

namespace sieve::learn {

// Every PolicyConfig field; missing keys keep their defaults, unknown keys are an error
// (std::invalid_argument naming the key) so a typo never silently changes a run.
policy::PolicyConfig policy_config_from_json(const nlohmann::json& j);
nlohmann::json policy_config_to_json(const policy::PolicyConfig& c);

// A training config file as JSON, with its "base" resolved: a config that names "base": F
// (a path relative to the file's own folder, or absolute) is F's config with this file's keys
// put over it, one key at a time, so a variant of a measured config states only what it changes.
// Bases chain to any depth (the committed configs use at most one). std::invalid_argument names
// the file on bad JSON, a "base" that is not a string, or a cycle (a file met twice in its chain);
// std::runtime_error when a file cannot be read.
nlohmann::json read_config_file(const std::string& path);

// Throws std::invalid_argument naming the first key of j not in `allowed`.
void check_keys(const nlohmann::json& j, const std::vector<std::string>& allowed, const char* what);

// Reads j[key] into `field` when the key is there. A value of the wrong kind is an error
// (std::invalid_argument naming the key): a fraction or an out-of-range number for an integer
// field ("steps": 1e20 or 2.5, "seed": -1), where a plain conversion would wrap or truncate.
template <class T>
void read_key(const nlohmann::json& j, const char* key, T& field) {
  auto it = j.find(key);
  if (it == j.end()) return;
  auto bad = [&](const char* want) {
    return std::invalid_argument(std::string("'") + key + "' must be " + want + ", got " + it->dump());
  };
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    if (!it->is_number_integer()) throw bad("an integer");
    if (it->is_number_unsigned()) {
      if (it->template get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<T>::max())) throw bad("in range");
    } else {
      const int64_t v = it->template get<int64_t>();
      if (v < 0 && std::is_unsigned_v<T>) throw bad("non-negative");
      if (std::is_signed_v<T> && (v < static_cast<int64_t>(std::numeric_limits<T>::min()) ||
                                  v > static_cast<int64_t>(std::numeric_limits<T>::max())))
        throw bad("in range");
    }
    field = it->template get<T>();
  } else if constexpr (std::is_floating_point_v<T>) {
    if (!it->is_number()) throw bad("a number");
    field = it->template get<T>();
  } else {
    field = it->template get<T>();
  }
}

}  // namespace sieve::learn
