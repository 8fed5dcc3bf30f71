// Finite-difference helpers for the policy tests (double precision, central differences).
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

#include "policy/tensor.h"

namespace sieve::policy::test {

inline std::vector<double> randn(size_t n, Rng& rng, double scale = 1.0) {
  std::vector<double> v(n);
  for (auto& x : v) x = scale * rng.normal();
  return v;
}

// Compares analytic[i] with (f(x+h) - f(x-h)) / 2h for every i of x (or `max_checks` evenly
// spread indices). Requires the analytic gradient to be non-zero somewhere (a guard
// against a test that checks nothing). Tolerance: |a - n| <= atol + rtol * max(|a|, |n|).
inline void expect_grad_close(std::vector<double>& x, const std::vector<double>& analytic,
                              const std::function<double()>& f, const char* what, double h = 1e-6,
                              double rtol = 1e-5, double atol = 1e-8, size_t max_checks = 0) {
  ASSERT_EQ(x.size(), analytic.size()) << what;
  double amax = 0;
  for (double a : analytic) amax = std::max(amax, std::abs(a));
  EXPECT_GT(amax, 1e-9) << what << ": analytic gradient is identically zero";
  size_t n = x.size();
  size_t stride = (max_checks && n > max_checks) ? n / max_checks : 1;
  int bad = 0;
  for (size_t i = 0; i < n; i += stride) {
    double old = x[i];
    x[i] = old + h;
    double fp = f();
    x[i] = old - h;
    double fm = f();
    x[i] = old;
    double num = (fp - fm) / (2 * h);
    double a = analytic[i];
    double tol = atol + rtol * std::max(std::abs(a), std::abs(num));
    if (std::abs(a - num) > tol && bad++ < 5)
      ADD_FAILURE() << what << "[" << i << "]: analytic " << a << " vs numeric " << num;
  }
  EXPECT_EQ(bad, 0) << what << ": " << bad << " mismatches";
}

inline double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

}  // namespace sieve::policy::test
