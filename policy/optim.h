// AdamW (decoupled weight decay, exactly torch.optim.AdamW's update), global-norm gradient
// clipping (torch.nn.utils.clip_grad_norm_), and learning-rate schedules. Moments share the
// parameter buffer's layout. Not thread-safe.
#pragma once
#include <string>
#include <vector>

#include "policy/tensor.h"

namespace sieve::policy {

struct AdamWConfig {
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.01;  // applied to slices with decay = true only
};

template <typename T>
class AdamWT {
 public:
  AdamWT(const ParamBuffer<T>& params, AdamWConfig cfg = {});
  // One update with learning rate lr of every slice whose name starts with `prefix`
  // (empty: all). Each slice keeps its own step count, as torch does per parameter.
  void step(ParamBuffer<T>& params, double lr, const std::string& prefix = "");
  const AdamWConfig& config() const { return cfg_; }
  std::vector<T>& m() { return m_; }
  std::vector<T>& v() { return v_; }
  std::vector<int64_t>& steps() { return t_; }

 private:
  AdamWConfig cfg_;
  std::vector<T> m_, v_;
  std::vector<int64_t> t_;
};
using AdamW = AdamWT<float>;

// Scales all gradients (of slices matching prefix) so that their global L2 norm is at most
// max_norm: coef = max_norm / (norm + 1e-6), applied if < 1. Returns the norm before clipping.
template <typename T>
double clip_grad_norm(ParamBuffer<T>& params, double max_norm, const std::string& prefix = "");

enum class LrShape { kConstant, kCosine, kLinear };
// Linear warm-up from 0 over warmup_steps, then constant / cosine / linear decay from
// base_lr to min_lr at total_steps (held at min_lr after).
struct LrSchedule {
  LrShape shape = LrShape::kConstant;
  double base_lr = 3e-4;
  double min_lr = 0.0;
  long warmup_steps = 0;
  long total_steps = 1;
  // Learning rate at 0-based step `step`.
  double at(long step) const;
};

}  // namespace sieve::policy
