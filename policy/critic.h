// Vector-valued critic Q(z, a, w) -> R^K for MO-VLA stage II (twin critics: two instances,
// plus target copies the learner keeps and updates with ParamBuffer::polyak_into).
//   input [z | a | w] (B, z_dim + act_dim + pref_dim) -> Linear-ReLU x layers -> Linear K.
// Forward is const with a caller-owned cache (thread-safe); backward writes gradients.
#pragma once
#include <vector>

#include "policy/tensor.h"

namespace sieve::policy {

struct CriticConfig {
  int z_dim = 512;   // PolicyConfig::z_dim()
  int act_dim = 16;  // PolicyConfig::act_dim() (flattened action chunk)
  int pref_dim = 2;
  int hidden = 256;
  int layers = 2;  // hidden layers
  void validate() const;
};

template <typename T>
struct CriticCache {
  int B = 0;
  std::vector<T> in;                      // (B, in_dim)
  std::vector<std::vector<T>> pre, post;  // per hidden layer (B, hidden)
  std::vector<T> q;                       // (B, K)
};

template <typename T>
class VectorCriticT {
 public:
  // Linear weights normal(0, 1/sqrt(fan_in)), biases zero; the output layer 0.1x smaller.
  explicit VectorCriticT(const CriticConfig& cfg, uint64_t seed = 2);
  const CriticConfig& config() const { return cfg_; }
  ParamBuffer<T>& params() { return p_; }
  const ParamBuffer<T>& params() const { return p_; }
  void zero_grad() { p_.zero_grad(); }
  // z (B, z_dim), a (B, act_dim), w (B, pref_dim) -> cache.q (B, pref_dim).
  void forward(const T* z, const T* a, const T* w, int B, CriticCache<T>& cache) const;
  // dq (B, pref_dim) -> parameter grads (+=); da (B, act_dim) += dQ/da . dq if non-null,
  // dz likewise.
  void backward(const CriticCache<T>& cache, const T* dq, T* da, T* dz = nullptr);

 private:
  CriticConfig cfg_;
  ParamBuffer<T> p_;
  std::vector<size_t> w_, b_;
  int in_dim_ = 0;
};

using VectorCritic = VectorCriticT<float>;

// For twin critics: per sample, the index (0 or 1) of the critic whose scalarised value
// w . Q is smaller (MO-VLA Eq. 18). q1, q2 (B, K), w (B, K).
template <typename T>
std::vector<int> min_scalarised(const T* q1, const T* q2, const T* w, int B, int K) {
  std::vector<int> j(B);
  for (int b = 0; b < B; ++b) {
    T s1 = 0, s2 = 0;
    for (int k = 0; k < K; ++k) {
      s1 += w[b * K + k] * q1[b * K + k];
      s2 += w[b * K + k] * q2[b * K + k];
    }
    j[b] = s2 < s1 ? 1 : 0;
  }
  return j;
}

}  // namespace sieve::policy
