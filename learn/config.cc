// The model and training configurations to and from JSON, with strict key checks. See config.h.
#include "learn/config.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

#include "common/files.h"

namespace sieve::learn {

namespace {
// `seen` holds the files of the chain so far, so a base that names one of them is a cycle; any
// chain without one ends (research configs stack one change on another, so chains grow long).
nlohmann::json read_config_chain(const std::string& path, std::vector<std::string>& seen) {
  std::error_code ec;
  std::string key = std::filesystem::weakly_canonical(path, ec).string();
  if (ec) key = path;
  if (std::find(seen.begin(), seen.end(), key) != seen.end())
    throw std::invalid_argument("config '" + path + "': its chain of bases comes back to it (a cycle)");
  seen.push_back(key);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument("config '" + path + "' is not valid JSON: " + e.what());
  }
  if (!j.is_object() || !j.contains("base")) return j;
  if (!j["base"].is_string()) throw std::invalid_argument("config '" + path + "': \"base\" must be a file name");
  std::filesystem::path base(j["base"].get<std::string>());
  if (base.is_relative()) base = std::filesystem::path(path).parent_path() / base;
  nlohmann::json merged = read_config_chain(base.string(), seen);
  if (!merged.is_object()) throw std::invalid_argument("config '" + base.string() + "' must be a JSON object");
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "base") merged[it.key()] = it.value();
  return merged;
}
}  // namespace

nlohmann::json read_config_file(const std::string& path) {
  std::vector<std::string> seen;
  return read_config_chain(path, seen);
}

void check_keys(const nlohmann::json& j, const std::vector<std::string>& allowed, const char* what) {
  if (!j.is_object()) throw std::invalid_argument(std::string(what) + " must be a JSON object");
  for (auto it = j.begin(); it != j.end(); ++it)
    if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end())
      throw std::invalid_argument(std::string("unknown key '") + it.key() + "' in " + what);
}

#define SIEVE_POLICY_FIELDS(X)                                                              \
  X(image_size) X(patch_size) X(num_views) X(d_model) X(num_layers) X(num_heads) X(mlp_ratio) \
  X(vocab_size) X(max_instr_len) X(state_dim) X(action_dim) X(chunk) X(pref_dim) X(prune_dim) \
  X(prune_tau) X(pref_embed) X(head_hidden1) X(head_hidden2) X(log_std_init) X(fastv_layer)

policy::PolicyConfig policy_config_from_json(const nlohmann::json& j) {
  std::vector<std::string> keys = {"head", "residual_hidden", "residual_scale", "residual_gain", "residual_raw_w", "residual_task", "residual_task_offset", "residual_task_slope", "residual_linear", "goal_head"};
#define X(f) keys.push_back(#f);
  SIEVE_POLICY_FIELDS(X)
#undef X
  check_keys(j, keys, "model config");
  policy::PolicyConfig c;
  try {
#define X(f) read_key(j, #f, c.f);
    SIEVE_POLICY_FIELDS(X)
#undef X
    read_key(j, "residual_hidden", c.residual_hidden);
    read_key(j, "residual_scale", c.residual_scale);
    read_key(j, "residual_gain", c.residual_gain);
    read_key(j, "residual_raw_w", c.residual_raw_w);
    read_key(j, "residual_task", c.residual_task);
    read_key(j, "residual_task_offset", c.residual_task_offset);
    read_key(j, "residual_task_slope", c.residual_task_slope);
    read_key(j, "residual_linear", c.residual_linear);
    read_key(j, "goal_head", c.goal_head);
    std::string head = j.value("head", std::string("film"));
    if (head == "film") c.head = policy::HeadKind::kFilm;
    else if (head == "concat") c.head = policy::HeadKind::kConcat;
    else throw std::invalid_argument("model head must be 'film' or 'concat', got '" + head + "'");
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("model config: ") + e.what());
  }
  c.validate();
  return c;
}

nlohmann::json policy_config_to_json(const policy::PolicyConfig& c) {
  nlohmann::json j;
#define X(f) j[#f] = c.f;
  SIEVE_POLICY_FIELDS(X)
#undef X
  j["head"] = c.head == policy::HeadKind::kFilm ? "film" : "concat";
  if (c.residual_hidden > 0) {  // absent without the branch: older run folders resume
    j["residual_hidden"] = c.residual_hidden;
    j["residual_scale"] = c.residual_scale;
    if (c.residual_gain) j["residual_gain"] = true;
    if (c.residual_raw_w) j["residual_raw_w"] = true;
    if (c.residual_task) j["residual_task"] = true;
    if (c.residual_task_offset) j["residual_task_offset"] = true;
    if (c.residual_task_slope) j["residual_task_slope"] = true;
    if (c.residual_linear) j["residual_linear"] = true;
  }
  if (c.goal_head) j["goal_head"] = true;  // likewise
  return j;
}

}  // namespace sieve::learn
