// Squashed (tanh) diagonal Gaussian over a flattened action chunk: u ~ N(mu, exp(log_std)^2),
// a = tanh(u). The mean action is tanh(mu). Log-probabilities include the tanh correction
// log(1 - a^2 + 1e-6) (as CAPQL / SAC). Pure functions: thread-safe.
#pragma once
#include <algorithm>
#include <cmath>

#include "policy/tensor.h"

namespace sieve::policy {

constexpr double kSquashEps = 1e-6;
constexpr double kLog2Pi = 1.8378770664093453;

// Draws u = mu + std * eps and a = tanh(u) for n elements; eps_out (optional) keeps eps.
template <typename T>
void squashed_sample(const T* mu, const T* log_std, int n, Rng& rng, T* u_out, T* a_out,
                     T* eps_out = nullptr) {
  for (int i = 0; i < n; ++i) {
    T e = static_cast<T>(rng.normal());
    T u = mu[i] + std::exp(log_std[i]) * e;
    if (eps_out) eps_out[i] = e;
    if (u_out) u_out[i] = u;
    if (a_out) a_out[i] = std::tanh(u);
  }
}

// atanh of an action clamped to (-1 + 1e-6, 1 - 1e-6): the pre-tanh sample of a stored action.
template <typename T>
T squashed_atanh(T a) {
  const T lim = T(1) - T(kSquashEps);
  a = std::clamp(a, -lim, lim);
  return T(0.5) * std::log((T(1) + a) / (T(1) - a));
}

// log pi(a) for a = tanh(u), u given (pre-tanh):
//   sum_i -0.5 ((u - mu)/s)^2 - log s - 0.5 log 2pi - log(1 - tanh(u)^2 + 1e-6).
template <typename T>
T squashed_log_prob(const T* mu, const T* log_std, const T* u, int n) {
  T lp = 0;
  for (int i = 0; i < n; ++i) {
    T s = std::exp(log_std[i]);
    T z = (u[i] - mu[i]) / s;
    T a = std::tanh(u[i]);
    lp += T(-0.5) * z * z - log_std[i] - T(0.5 * kLog2Pi) - std::log(T(1) - a * a + T(kSquashEps));
  }
  return lp;
}
// Gradient of g * log pi w.r.t. mu and log_std with u held fixed (likelihood-ratio use:
// GRPO, BC by max likelihood): dmu += g (u - mu) / s^2; dlog_std += g (z^2 - 1). (+=)
template <typename T>
void squashed_log_prob_backward(const T* mu, const T* log_std, const T* u, int n, T g, T* dmu,
                                T* dlog_std) {
  for (int i = 0; i < n; ++i) {
    T s = std::exp(log_std[i]);
    T z = (u[i] - mu[i]) / s;
    if (dmu) dmu[i] += g * z / s;
    if (dlog_std) dlog_std[i] += g * (z * z - T(1));
  }
}
// Reparameterised sample u = mu + s eps (eps fixed): log pi as a function of (mu, log_std)
// is sum -0.5 eps^2 - log s - 0.5 log 2pi - log(1 - tanh(u)^2 + 1e-6). Gradient of g * log pi
// (CAPQL actor entropy term): with a = tanh(u), c = 2 a (1 - a^2) / (1 - a^2 + 1e-6):
//   dmu += g c ; dlog_std += g (c s eps - 1). (+=)
template <typename T>
void squashed_rsample_log_prob_backward(const T* mu, const T* log_std, const T* eps, int n, T g,
                                        T* dmu, T* dlog_std) {
  for (int i = 0; i < n; ++i) {
    T s = std::exp(log_std[i]);
    T u = mu[i] + s * eps[i];
    T a = std::tanh(u);
    T c = T(2) * a * (T(1) - a * a) / (T(1) - a * a + T(kSquashEps));
    if (dmu) dmu[i] += g * c;
    if (dlog_std) dlog_std[i] += g * (c * s * eps[i] - T(1));
  }
}
// Entropy of the (unsquashed) base Gaussian: sum 0.5 + 0.5 log 2pi + log_std. The squashed
// entropy has no closed form; estimate it as -mean log pi of samples.
template <typename T>
T gaussian_entropy(const T* log_std, int n) {
  T h = 0;
  for (int i = 0; i < n; ++i) h += T(0.5 + 0.5 * kLog2Pi) + log_std[i];
  return h;
}
// Monte-Carlo estimate of the squashed entropy from `samples` draws.
template <typename T>
T squashed_entropy_estimate(const T* mu, const T* log_std, int n, int samples, Rng& rng) {
  std::vector<T> u(n);
  T acc = 0;
  for (int s = 0; s < samples; ++s) {
    squashed_sample<T>(mu, log_std, n, rng, u.data(), nullptr);
    acc -= squashed_log_prob<T>(mu, log_std, u.data(), n);
  }
  return acc / samples;
}

}  // namespace sieve::policy
