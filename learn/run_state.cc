#include "learn/run_state.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/files.h"
#include "policy/checkpoint.h"

namespace sieve::learn {

RunState::RunState(std::string dir, const nlohmann::json& config) : dir_(std::move(dir)) {
  make_dirs(dir_);
  std::string path = dir_ + "/config.json";
  if (std::filesystem::exists(path)) {
    auto old = nlohmann::json::parse(read_file(path), nullptr, false);
    if (old.is_discarded() || old != config)
      throw std::runtime_error("'" + path + "' holds a different configuration; use a new --out folder "
                               "or the same configuration to resume");
  } else {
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
  if (!adam || adam->tensors.size() != 3) throw std::runtime_error("'" + path + "' lacks the optimiser state");
  opt.m() = adam->tensors[0].data;
  opt.v() = adam->tensors[1].data;
  opt.steps().assign(adam->tensors[2].data.begin(), adam->tensors[2].data.end());
  if (extra)
    for (auto& g : ck.groups)
      if (g.name != "policy" && g.name != "adamw") extra->push_back(g);
  auto meta = nlohmann::json::parse(ck.metadata);
  long step = meta.at("step").get<long>();
  // Keep only metrics up to the resumed step.
  std::string mpath = dir_ + "/metrics.jsonl";
  if (std::filesystem::exists(mpath)) {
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
  std::ofstream out(dir_ + "/metrics.jsonl", std::ios::app);
  out << row.dump() << "\n";
  out.flush();
}

void RunState::save(const policy::Policy& p, policy::AdamW& opt, const policy::Tokenizer& tok, long step,
                    const std::vector<policy::TensorGroup>& extra) {
  policy::TensorGroup adam{"adamw", {}};
  const int64_t n = static_cast<int64_t>(opt.m().size());
  adam.tensors.push_back({"m", {n}, opt.m()});
  adam.tensors.push_back({"v", {n}, opt.v()});
  std::vector<float> steps(opt.steps().begin(), opt.steps().end());
  adam.tensors.push_back({"steps", {static_cast<int64_t>(steps.size())}, steps});
  nlohmann::json meta = {{"step", step}};
  std::vector<policy::TensorGroup> groups{adam};
  groups.insert(groups.end(), extra.begin(), extra.end());
  policy::save_checkpoint(dir_ + "/last.ckpt", p, tok, meta.dump(), groups);
}

}  // namespace sieve::learn
