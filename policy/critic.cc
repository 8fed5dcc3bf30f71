// The twin vector-valued critics of stage II: forward, backward, Polyak targets. See critic.h.
#include "policy/critic.h"

#include <cstring>
#include <stdexcept>

#include "policy/layers.h"

namespace sieve::policy {

void CriticConfig::validate() const {
  if (z_dim < 0 || act_dim < 1 || pref_dim < 1 || hidden < 1 || layers < 1)
    throw std::invalid_argument("CriticConfig: dims must be positive (z_dim >= 0)");
}

template <typename T>
VectorCriticT<T>::VectorCriticT(const CriticConfig& cfg, uint64_t seed) : cfg_(cfg) {
  cfg_.validate();
  in_dim_ = cfg_.z_dim + cfg_.act_dim + cfg_.pref_dim;
  int in = in_dim_;
  for (int l = 0; l <= cfg_.layers; ++l) {
    int out = l == cfg_.layers ? cfg_.pref_dim : cfg_.hidden;
    std::string n = "critic.fc" + std::to_string(l);
    w_.push_back(p_.add(n + ".w", {out, in}, true));
    b_.push_back(p_.add(n + ".b", {out}, false));
    in = out;
  }
  p_.finalize();
  Rng rng(seed);
  for (size_t l = 0; l < w_.size(); ++l) {
    const auto& s = p_.slice(w_[l]);
    double std = (l + 1 == w_.size() ? 0.1 : 1.0) / std::sqrt(static_cast<double>(s.cols()));
    for (size_t i = 0; i < s.size; ++i) p_.ptr(w_[l])[i] = static_cast<T>(std * rng.normal());
  }
}

template <typename T>
void VectorCriticT<T>::forward(const T* z, const T* a, const T* w, int B, CriticCache<T>& c) const {
  if (B <= 0) throw std::invalid_argument("VectorCritic: batch must be > 0");
  c.B = B;
  c.in.resize(static_cast<size_t>(B) * in_dim_);
  for (int b = 0; b < B; ++b) {
    T* dst = c.in.data() + static_cast<size_t>(b) * in_dim_;
    if (cfg_.z_dim)
      std::memcpy(dst, z + static_cast<size_t>(b) * cfg_.z_dim, sizeof(T) * cfg_.z_dim);
    std::memcpy(dst + cfg_.z_dim, a + static_cast<size_t>(b) * cfg_.act_dim,
                sizeof(T) * cfg_.act_dim);
    std::memcpy(dst + cfg_.z_dim + cfg_.act_dim, w + static_cast<size_t>(b) * cfg_.pref_dim,
                sizeof(T) * cfg_.pref_dim);
  }
  c.pre.resize(cfg_.layers);
  c.post.resize(cfg_.layers);
  const T* x = c.in.data();
  int in = in_dim_;
  for (int l = 0; l < cfg_.layers; ++l) {
    c.pre[l].resize(static_cast<size_t>(B) * cfg_.hidden);
    c.post[l].resize(c.pre[l].size());
    linear_forward<T>(c.pre[l].data(), x, p_.ptr(w_[l]), p_.ptr(b_[l]), B, in, cfg_.hidden);
    relu_forward<T>(c.post[l].data(), c.pre[l].data(), c.pre[l].size());
    x = c.post[l].data();
    in = cfg_.hidden;
  }
  c.q.resize(static_cast<size_t>(B) * cfg_.pref_dim);
  linear_forward<T>(c.q.data(), x, p_.ptr(w_.back()), p_.ptr(b_.back()), B, in, cfg_.pref_dim);
}

template <typename T>
void VectorCriticT<T>::backward(const CriticCache<T>& c, const T* dq, T* da, T* dz) {
  const int B = c.B, Hd = cfg_.hidden, L = cfg_.layers;
  std::vector<T> dh(static_cast<size_t>(B) * Hd, T(0)), dpre;
  linear_backward<T>(dh.data(), p_.gptr(w_.back()), p_.gptr(b_.back()), dq, c.post[L - 1].data(),
                     p_.ptr(w_.back()), B, Hd, cfg_.pref_dim);
  for (int l = L - 1; l >= 0; --l) {
    dpre.assign(dh.size(), T(0));
    relu_backward<T>(dpre.data(), dh.data(), c.pre[l].data(), dpre.size());
    int in = l == 0 ? in_dim_ : Hd;
    const T* x = l == 0 ? c.in.data() : c.post[l - 1].data();
    dh.assign(static_cast<size_t>(B) * in, T(0));
    linear_backward<T>(dh.data(), p_.gptr(w_[l]), p_.gptr(b_[l]), dpre.data(), x, p_.ptr(w_[l]), B,
                       in, Hd);
  }
  for (int b = 0; b < B; ++b) {
    const T* src = dh.data() + static_cast<size_t>(b) * in_dim_;
    if (dz)
      for (int j = 0; j < cfg_.z_dim; ++j) dz[static_cast<size_t>(b) * cfg_.z_dim + j] += src[j];
    if (da)
      for (int j = 0; j < cfg_.act_dim; ++j)
        da[static_cast<size_t>(b) * cfg_.act_dim + j] += src[cfg_.z_dim + j];
  }
}

template class VectorCriticT<float>;
template class VectorCriticT<double>;

}  // namespace sieve::policy
