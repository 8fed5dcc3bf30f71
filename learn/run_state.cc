// RunState (a training run's folder: config, metrics, last.ckpt) and the by-name optimiser-state helpers.
#include "learn/run_state.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/files.h"
#include "common/ranks.h"
#include "policy/checkpoint.h"

namespace sieve::learn {

const policy::NamedTensor& find_tensor(const policy::TensorGroup& g, const std::string& name, const std::string& what) {
  for (const auto& t : g.tensors)
    if (t.name == name) return t;
  throw std::runtime_error(what + ": tensor group '" + g.name + "' lacks tensor '" + name + "'");
}

void append_adamw(const std::string& prefix, policy::AdamW& opt, std::vector<policy::NamedTensor>& out) {
  out.push_back({prefix + "m", {static_cast<int64_t>(opt.m().size())}, opt.m()});
  out.push_back({prefix + "v", {static_cast<int64_t>(opt.v().size())}, opt.v()});
  std::vector<float> steps(opt.steps().begin(), opt.steps().end());
  out.push_back({prefix + "steps", {static_cast<int64_t>(steps.size())}, steps});
}

void restore_adamw(const policy::TensorGroup& g, const std::string& prefix, policy::AdamW& opt, const std::string& what) {
  const auto& m = find_tensor(g, prefix + "m", what);
  const auto& v = find_tensor(g, prefix + "v", what);
  const auto& steps = find_tensor(g, prefix + "steps", what);
  if (m.data.size() != opt.m().size() || v.data.size() != opt.v().size() || steps.data.size() != opt.steps().size())
    throw std::runtime_error(what + ": the optimiser state '" + g.name + "/" + prefix + "*' has another size than the model");
  opt.m() = m.data;
  opt.v() = v.data;
  opt.steps().assign(steps.data.begin(), steps.data.end());
}

RunState::RunState(std::string dir, const nlohmann::json& config) : dir_(std::move(dir)) {
  make_dirs(dir_);
  std::string path = dir_ + "/config.json";
  if (std::filesystem::exists(path)) {
    auto old = nlohmann::json::parse(read_file(path), nullptr, false);
    if (old.is_discarded() || old != config)
      throw std::runtime_error("'" + path + "' holds a different configuration; use a new --out folder "
                               "or the same configuration to resume");
  } else if (ranks::root()) {
    write_file_atomic(path, config.dump(2) + "\n");
  }
}

long RunState::resume(policy::Policy& p, policy::AdamW& opt, std::vector<policy::TensorGroup>* extra) {
  std::string path = dir_ + "/last.ckpt";
  if (!std::filesystem::exists(path)) return 0;
  auto ck = policy::load_checkpoint(path);
  if (!(ck.config == p.config())) throw std::runtime_error("'" + path + "' was trained with another model config");
  policy::from_group(*ck.group("policy"), p.params(), path);
  const auto* adam = ck.group("adamw");
  if (!adam) throw std::runtime_error("'" + path + "' lacks the optimiser state");
  restore_adamw(*adam, "", opt, "'" + path + "'");
  if (extra)
    for (auto& g : ck.groups)
      if (g.name != "policy" && g.name != "adamw") extra->push_back(g);
  auto meta = nlohmann::json::parse(ck.metadata);
  long step = meta.at("step").get<long>();
  // Keep only metrics up to the resumed step.
  std::string mpath = dir_ + "/metrics.jsonl";
  if (ranks::root() && std::filesystem::exists(mpath)) {
    std::istringstream in(read_file(mpath));
    std::string line, kept;
    while (std::getline(in, line)) {
      auto j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.value("step", 0L) <= step) kept += line + "\n";
    }
    write_file_atomic(mpath, kept);
  }
  return step;
}

void RunState::log(const nlohmann::json& row) {
  if (!ranks::root()) return;
  std::ofstream out(dir_ + "/metrics.jsonl", std::ios::app);
  out << row.dump() << "\n";
  out.flush();
}

void RunState::save(const policy::Policy& p, policy::AdamW& opt, const policy::Tokenizer& tok, long step,
                    const std::vector<policy::TensorGroup>& extra) {
  if (!ranks::root()) return;
  policy::TensorGroup adam{"adamw", {}};
  append_adamw("", opt, adam.tensors);
  nlohmann::json meta = {{"step", step}};
  std::vector<policy::TensorGroup> groups{adam};
  groups.insert(groups.end(), extra.begin(), extra.end());
  policy::save_checkpoint(dir_ + "/last.ckpt", p, tok, meta.dump(), groups);
}

}  // namespace sieve::learn
