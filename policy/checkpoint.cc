// Policy checkpoints: writing and reading the versioned, checksummed file. See checkpoint.h.
#include "policy/checkpoint.h"

#include <stdexcept>

#include "common/binio.h"

namespace sieve::policy {

template <typename T>
TensorGroup to_group(const std::string& name, const ParamBuffer<T>& p) {
  TensorGroup g;
  g.name = name;
  for (const auto& s : p.slices()) {
    NamedTensor t;
    t.name = s.name;
    t.shape = s.shape;
    t.data.resize(s.size);
    for (size_t i = 0; i < s.size; ++i) t.data[i] = static_cast<float>(p.data()[s.offset + i]);
    g.tensors.push_back(std::move(t));
  }
  return g;
}

template <typename T>
void from_group(const TensorGroup& g, ParamBuffer<T>& p, const std::string& what) {
  if (g.tensors.size() != p.slices().size())
    throw std::runtime_error(what + ": group '" + g.name + "' has " +
                             std::to_string(g.tensors.size()) + " tensors, the model expects " +
                             std::to_string(p.slices().size()));
  for (size_t i = 0; i < g.tensors.size(); ++i) {
    const auto& t = g.tensors[i];
    const auto& s = p.slice(i);
    if (t.name != s.name || t.shape != s.shape || t.data.size() != s.size)
      throw std::runtime_error(what + ": tensor '" + t.name + "' does not match the model's '" +
                               s.name + "' (name or shape)");
    for (size_t j = 0; j < s.size; ++j) p.data()[s.offset + j] = static_cast<T>(t.data[j]);
  }
}

template TensorGroup to_group<float>(const std::string&, const ParamBuffer<float>&);
template TensorGroup to_group<double>(const std::string&, const ParamBuffer<double>&);
template void from_group<float>(const TensorGroup&, ParamBuffer<float>&, const std::string&);
template void from_group<double>(const TensorGroup&, ParamBuffer<double>&, const std::string&);

namespace {

// The config as (key, value) pairs: readers accept any order and ignore unknown keys of a
// newer minor layout, but every key they need must be present.
std::vector<std::pair<std::string, double>> config_pairs(const PolicyConfig& c) {
  std::vector<std::pair<std::string, double>> kv = {{"image_size", c.image_size},       {"patch_size", c.patch_size},
          {"num_views", c.num_views},         {"d_model", c.d_model},
          {"num_layers", c.num_layers},       {"num_heads", c.num_heads},
          {"mlp_ratio", c.mlp_ratio},         {"vocab_size", c.vocab_size},
          {"max_instr_len", c.max_instr_len}, {"state_dim", c.state_dim},
          {"action_dim", c.action_dim},       {"chunk", c.chunk},
          {"pref_dim", c.pref_dim},           {"prune_dim", c.prune_dim},
          {"prune_tau", c.prune_tau},         {"head", static_cast<int>(c.head)},
          {"pref_embed", c.pref_embed},       {"head_hidden1", c.head_hidden1},
          {"head_hidden2", c.head_hidden2},   {"log_std_init", c.log_std_init},
          {"fastv_layer", c.fastv_layer}};
  if (c.residual_hidden > 0) {  // only with the branch: other checkpoints keep their bytes
    kv.emplace_back("residual_hidden", c.residual_hidden);
    kv.emplace_back("residual_scale", c.residual_scale);
    if (c.residual_gain) kv.emplace_back("residual_gain", 1);
    if (c.residual_raw_w) kv.emplace_back("residual_raw_w", 1);
    if (c.residual_task) kv.emplace_back("residual_task", 1);
    if (c.residual_task_offset) kv.emplace_back("residual_task_offset", 1);
    if (c.residual_task_slope) kv.emplace_back("residual_task_slope", 1);
    if (c.residual_linear) kv.emplace_back("residual_linear", 1);
  }
  if (c.goal_head) kv.emplace_back("goal_head", 1);  // likewise
  return kv;
}

PolicyConfig config_from_pairs(const std::vector<std::pair<std::string, double>>& kv,
                               const std::string& path) {
  auto get = [&](const char* key) {
    for (auto& [k, v] : kv)
      if (k == key) return v;
    throw std::runtime_error(path + ": checkpoint config lacks '" + key + "'");
  };
  PolicyConfig c;
  auto geti = [&](const char* key) { return static_cast<int>(get(key)); };
  c.image_size = geti("image_size");
  c.patch_size = geti("patch_size");
  c.num_views = geti("num_views");
  c.d_model = geti("d_model");
  c.num_layers = geti("num_layers");
  c.num_heads = geti("num_heads");
  c.mlp_ratio = geti("mlp_ratio");
  c.vocab_size = geti("vocab_size");
  c.max_instr_len = geti("max_instr_len");
  c.state_dim = geti("state_dim");
  c.action_dim = geti("action_dim");
  c.chunk = geti("chunk");
  c.pref_dim = geti("pref_dim");
  c.prune_dim = geti("prune_dim");
  c.prune_tau = get("prune_tau");
  c.head = static_cast<HeadKind>(geti("head"));
  c.pref_embed = geti("pref_embed");
  c.head_hidden1 = geti("head_hidden1");
  c.head_hidden2 = geti("head_hidden2");
  c.log_std_init = get("log_std_init");
  c.fastv_layer = geti("fastv_layer");
  for (auto& [k, v] : kv) {  // absent from checkpoints written before the residual branch
    if (k == "residual_hidden") c.residual_hidden = static_cast<int>(v);
    if (k == "residual_scale") c.residual_scale = v;
    if (k == "residual_gain") c.residual_gain = v != 0;
    if (k == "residual_raw_w") c.residual_raw_w = v != 0;
    if (k == "residual_task") c.residual_task = v != 0;
    if (k == "residual_task_offset") c.residual_task_offset = v != 0;
    if (k == "residual_task_slope") c.residual_task_slope = v != 0;
    if (k == "residual_linear") c.residual_linear = v != 0;
    if (k == "goal_head") c.goal_head = v != 0;
  }
  try {
    c.validate();
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": invalid checkpoint config: " + e.what());
  }
  return c;
}

}  // namespace

const TensorGroup* Checkpoint::group(const std::string& name) const {
  for (auto& g : groups)
    if (g.name == name) return &g;
  return nullptr;
}

Policy Checkpoint::make_policy() const {
  Policy p(config);
  const TensorGroup* g = group("policy");
  if (!g) throw std::runtime_error("checkpoint has no 'policy' tensor group");
  from_group(*g, p.params(), "checkpoint");
  return p;
}

void save_checkpoint(const std::string& path, const Policy& policy, const Tokenizer& tok,
                     const std::string& metadata, const std::vector<TensorGroup>& extra) {
  if (tok.size() > policy.config().vocab_size)
    throw std::invalid_argument("save_checkpoint: tokenizer has more words than vocab_size");
  BinaryWriter w(kCheckpointMagic, kCheckpointVersion);
  auto kv = config_pairs(policy.config());
  w.put<uint32_t>(static_cast<uint32_t>(kv.size()));
  for (auto& [k, v] : kv) {
    w.put_string(k);
    w.put<double>(v);
  }
  w.put<uint32_t>(static_cast<uint32_t>(tok.size()));
  for (auto& word : tok.words()) w.put_string(word);
  w.put_string(metadata);
  std::vector<TensorGroup> groups;
  groups.push_back(to_group("policy", policy.params()));
  for (auto& g : extra) groups.push_back(g);
  w.put<uint32_t>(static_cast<uint32_t>(groups.size()));
  for (auto& g : groups) {
    w.put_string(g.name);
    w.put<uint32_t>(static_cast<uint32_t>(g.tensors.size()));
    for (auto& t : g.tensors) {
      w.put_string(t.name);
      w.put<uint32_t>(static_cast<uint32_t>(t.shape.size()));
      for (auto d : t.shape) w.put<int64_t>(d);
      w.put_vector(t.data);
    }
  }
  w.write_atomic(path);
}

Checkpoint load_checkpoint(const std::string& path) {
  BinaryReader r = BinaryReader::from_file(path, kCheckpointMagic, kCheckpointVersion);
  Checkpoint ck;
  uint32_t nkv = r.get<uint32_t>();
  if (nkv > 1000) r.fail("implausible config size");
  std::vector<std::pair<std::string, double>> kv;
  for (uint32_t i = 0; i < nkv; ++i) {
    std::string k = r.get_string();
    double v = r.get<double>();
    kv.emplace_back(std::move(k), v);
  }
  ck.config = config_from_pairs(kv, path);
  uint32_t nw = r.get<uint32_t>();
  if (nw > r.remaining()) r.fail("implausible vocabulary size");
  std::vector<std::string> words;
  for (uint32_t i = 0; i < nw; ++i) words.push_back(r.get_string());
  try {
    ck.tokenizer = Tokenizer::from_words(std::move(words));
  } catch (const std::exception& e) {
    r.fail(e.what());
  }
  ck.metadata = r.get_string();
  uint32_t ng = r.get<uint32_t>();
  if (ng > r.remaining()) r.fail("implausible group count");
  for (uint32_t gi = 0; gi < ng; ++gi) {
    TensorGroup g;
    g.name = r.get_string();
    uint32_t nt = r.get<uint32_t>();
    if (nt > r.remaining()) r.fail("implausible tensor count");
    for (uint32_t ti = 0; ti < nt; ++ti) {
      NamedTensor t;
      t.name = r.get_string();
      uint32_t nd = r.get<uint32_t>();
      if (nd > 8) r.fail("tensor '" + t.name + "' has too many dimensions");
      size_t numel = 1;
      for (uint32_t d = 0; d < nd; ++d) {
        int64_t v = r.get<int64_t>();
        if (v < 0) r.fail("tensor '" + t.name + "' has a negative dimension");
        t.shape.push_back(v);
        numel *= static_cast<size_t>(v);
      }
      t.data = r.get_vector<float>();
      if (t.data.size() != numel) r.fail("tensor '" + t.name + "' size does not match its shape");
      g.tensors.push_back(std::move(t));
    }
    ck.groups.push_back(std::move(g));
  }
  if (!r.at_end()) r.fail("trailing bytes after the last tensor group");
  if (ck.tokenizer.size() > ck.config.vocab_size) r.fail("vocabulary larger than vocab_size");
  const TensorGroup* pg = ck.group("policy");
  if (!pg) r.fail("no 'policy' tensor group");
  // Validate the policy group against the config now, so errors name the file.
  Policy probe(ck.config, 1);
  from_group(*pg, probe.params(), path);
  return ck;
}

}  // namespace sieve::policy
