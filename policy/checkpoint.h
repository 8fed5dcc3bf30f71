// Policy checkpoints: one versioned, checksummed file written atomically (common/binio.h).
//   magic "SIEVEPOL" | u32 version | config (key/value list) | vocabulary | metadata
//   (an arbitrary string, by convention a JSON manifest) | tensor groups | CRC-32.
// The group "policy" holds the policy's parameters; callers may add groups of their own
// (critics, target critics, optimiser moments) and read them back by name. Tensors are
// float32, so save -> load is bit-exact for a float policy. A truncated, corrupted or
// mismatched file throws std::runtime_error naming the file.
#pragma once
#include <string>
#include <vector>

#include "policy/policy.h"
#include "policy/tokenizer.h"

namespace sieve::policy {

struct NamedTensor {
  std::string name;
  std::vector<int64_t> shape;
  std::vector<float> data;
};
struct TensorGroup {
  std::string name;
  std::vector<NamedTensor> tensors;
};

// A group holding every slice of `params` (converted to float).
template <typename T>
TensorGroup to_group(const std::string& name, const ParamBuffer<T>& params);
// Copies a group into `params`: names and shapes must match exactly (std::runtime_error
// naming `what` and the first offending tensor otherwise).
template <typename T>
void from_group(const TensorGroup& g, ParamBuffer<T>& params, const std::string& what);

struct Checkpoint {
  PolicyConfig config;
  Tokenizer tokenizer;
  std::string metadata;             // e.g. a JSON manifest: how it was made, what it scored
  std::vector<TensorGroup> groups;  // "policy" first
  const TensorGroup* group(const std::string& name) const;
  // A float policy with the "policy" group's weights.
  Policy make_policy() const;
};

constexpr char kCheckpointMagic[9] = "SIEVEPOL";
constexpr uint32_t kCheckpointVersion = 1;

// Writes policy + tokenizer + metadata + extra groups to `path` atomically.
void save_checkpoint(const std::string& path, const Policy& policy, const Tokenizer& tokenizer,
                     const std::string& metadata, const std::vector<TensorGroup>& extra = {});
// Reads and validates the whole file.
Checkpoint load_checkpoint(const std::string& path);

}  // namespace sieve::policy
