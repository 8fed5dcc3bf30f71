// AdamW, global-norm gradient clipping and learning-rate schedules. See optim.h.
#include "policy/optim.h"

#include <cmath>
#include <stdexcept>

namespace sieve::policy {

template <typename T>
AdamWT<T>::AdamWT(const ParamBuffer<T>& p, AdamWConfig cfg)
    : cfg_(cfg), m_(p.size(), T(0)), v_(p.size(), T(0)), t_(p.slices().size(), 0) {}

template <typename T>
void AdamWT<T>::step(ParamBuffer<T>& p, double lr, const std::string& prefix) {
  if (p.size() != m_.size()) throw std::invalid_argument("AdamW: parameter buffer changed size");
  const double b1 = cfg_.beta1, b2 = cfg_.beta2;
  for (size_t si = 0; si < p.slices().size(); ++si) {
    const ParamSlice& s = p.slice(si);
    if (!prefix.empty() && s.name.rfind(prefix, 0) != 0) continue;
    const int64_t t = ++t_[si];
    const double bc1 = 1.0 - std::pow(b1, static_cast<double>(t));
    const double bc2 = 1.0 - std::pow(b2, static_cast<double>(t));
    const T step_size = static_cast<T>(lr / bc1);
    const T bc2_sqrt = static_cast<T>(std::sqrt(bc2));
    const T decay = static_cast<T>(s.decay ? 1.0 - lr * cfg_.weight_decay : 1.0);
    T* w = p.data() + s.offset;
    const T* g = p.grad() + s.offset;
    T* m = m_.data() + s.offset;
    T* v = v_.data() + s.offset;
    for (size_t i = 0; i < s.size; ++i) {
      w[i] *= decay;
      m[i] = static_cast<T>(b1) * m[i] + static_cast<T>(1 - b1) * g[i];
      v[i] = static_cast<T>(b2) * v[i] + static_cast<T>(1 - b2) * g[i] * g[i];
      T denom = std::sqrt(v[i]) / bc2_sqrt + static_cast<T>(cfg_.eps);
      w[i] -= step_size * m[i] / denom;
    }
  }
}

template <typename T>
double clip_grad_norm(ParamBuffer<T>& p, double max_norm, const std::string& prefix) {
  double ss = 0;
  for (const auto& s : p.slices()) {
    if (!prefix.empty() && s.name.rfind(prefix, 0) != 0) continue;
    const T* g = p.grad() + s.offset;
    for (size_t i = 0; i < s.size; ++i) ss += static_cast<double>(g[i]) * g[i];
  }
  double norm = std::sqrt(ss);
  double coef = max_norm / (norm + 1e-6);
  if (coef < 1.0) {
    for (const auto& s : p.slices()) {
      if (!prefix.empty() && s.name.rfind(prefix, 0) != 0) continue;
      T* g = p.grad() + s.offset;
      for (size_t i = 0; i < s.size; ++i) g[i] *= static_cast<T>(coef);
    }
  }
  return norm;
}

double LrSchedule::at(long step) const {
  if (step < warmup_steps) return base_lr * static_cast<double>(step + 1) / warmup_steps;
  if (shape == LrShape::kConstant) return base_lr;
  long span = std::max(1L, total_steps - warmup_steps);
  double frac = std::min(1.0, static_cast<double>(step - warmup_steps) / span);
  if (shape == LrShape::kLinear) return base_lr + (min_lr - base_lr) * frac;
  return min_lr + 0.5 * (base_lr - min_lr) * (1.0 + std::cos(3.141592653589793 * frac));
}

template class AdamWT<float>;
template class AdamWT<double>;
template double clip_grad_norm<float>(ParamBuffer<float>&, double, const std::string&);
template double clip_grad_norm<double>(ParamBuffer<double>&, double, const std::string&);

}  // namespace sieve::policy
