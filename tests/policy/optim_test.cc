// AdamW against a hand-written reference update, gradient clipping, learning-rate
// schedules, the squashed Gaussian's log-probability gradients, and the vector critic.
#include "policy/optim.h"

#include <gtest/gtest.h>

#include <cmath>

#include "fd.h"
#include "policy/critic.h"
#include "policy/distribution.h"

namespace sieve::policy {
namespace {

TEST(AdamW, MatchesTheDecoupledUpdateAndSkipsDecayWhereAsked) {
  ParamBuffer<double> p;
  p.add("a.w", {2}, true);
  p.add("a.b", {1}, false);
  p.finalize();
  p.data()[0] = 1.0;
  p.data()[1] = -2.0;
  p.data()[2] = 0.5;
  AdamWConfig cfg;
  cfg.weight_decay = 0.1;
  AdamWT<double> opt(p, cfg);
  double w[3] = {1.0, -2.0, 0.5}, m[3] = {0, 0, 0}, v[3] = {0, 0, 0};
  const double lr = 0.01, b1 = 0.9, b2 = 0.999, eps = 1e-8;
  for (int t = 1; t <= 5; ++t) {
    double g[3] = {0.3 * t, -0.1, 1.0 / t};
    for (int i = 0; i < 3; ++i) p.grad()[i] = g[i];
    opt.step(p, lr);
    for (int i = 0; i < 3; ++i) {
      if (i < 2) w[i] *= 1 - lr * 0.1;
      m[i] = b1 * m[i] + (1 - b1) * g[i];
      v[i] = b2 * v[i] + (1 - b2) * g[i] * g[i];
      double mh = m[i] / (1 - std::pow(b1, t)), vh = v[i] / (1 - std::pow(b2, t));
      w[i] -= lr * mh / (std::sqrt(vh) + eps);
    }
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(p.data()[i], w[i], 1e-12) << "step " << t;
  }
  // a prefix restricts the update
  double before = p.data()[0];
  double bias_before = p.data()[2];
  opt.step(p, lr, "a.b");
  EXPECT_EQ(p.data()[0], before);
  EXPECT_NE(p.data()[2], bias_before);
}

TEST(ClipGradNorm, ScalesOnlyWhenAboveTheLimit) {
  ParamBuffer<float> p;
  p.add("x", {2}, false);
  p.add("y", {1}, false);
  p.finalize();
  p.grad()[0] = 3;
  p.grad()[1] = 0;
  p.grad()[2] = 4;
  EXPECT_NEAR(clip_grad_norm(p, 10.0), 5.0, 1e-6);
  EXPECT_EQ(p.grad()[0], 3.0f);
  EXPECT_NEAR(clip_grad_norm(p, 1.0), 5.0, 1e-6);
  EXPECT_NEAR(p.grad()[0], 0.6f, 1e-6);
  EXPECT_NEAR(p.grad()[2], 0.8f, 1e-6);
  EXPECT_NEAR(clip_grad_norm(p, 1.0, "y"), 0.8, 1e-6);  // prefix: only "y" counts
}

TEST(LrSchedule, WarmupThenCosineOrLinearDecay) {
  LrSchedule s;
  s.shape = LrShape::kCosine;
  s.base_lr = 1.0;
  s.min_lr = 0.1;
  s.warmup_steps = 10;
  s.total_steps = 110;
  EXPECT_NEAR(s.at(0), 0.1, 1e-12);
  EXPECT_NEAR(s.at(9), 1.0, 1e-12);
  EXPECT_NEAR(s.at(10), 1.0, 1e-12);
  EXPECT_NEAR(s.at(60), 0.55, 1e-12);  // half way: (1 + 0.1) / 2
  EXPECT_NEAR(s.at(110), 0.1, 1e-12);
  EXPECT_NEAR(s.at(1000), 0.1, 1e-12);
  s.shape = LrShape::kLinear;
  EXPECT_NEAR(s.at(60), 0.55, 1e-12);
  EXPECT_NEAR(s.at(35), 1.0 - 0.9 * 0.25, 1e-12);
  s.shape = LrShape::kConstant;
  EXPECT_NEAR(s.at(500), 1.0, 1e-12);
}

TEST(SquashedGaussian, LogProbGradientsMatchFiniteDifferences) {
  Rng rng(1);
  const int n = 6;
  auto mu = test::randn(n, rng), ls = test::randn(n, rng, 0.3), u = test::randn(n, rng),
       eps = test::randn(n, rng);
  // likelihood-ratio form (u fixed)
  auto f = [&] { return squashed_log_prob(mu.data(), ls.data(), u.data(), n); };
  std::vector<double> dmu(n, 0), dls(n, 0);
  squashed_log_prob_backward(mu.data(), ls.data(), u.data(), n, 1.0, dmu.data(), dls.data());
  test::expect_grad_close(mu, dmu, f, "dmu");
  test::expect_grad_close(ls, dls, f, "dlog_std");
  // reparameterised form (eps fixed, u = mu + s eps)
  auto fr = [&] {
    std::vector<double> uu(n);
    for (int i = 0; i < n; ++i) uu[i] = mu[i] + std::exp(ls[i]) * eps[i];
    return squashed_log_prob(mu.data(), ls.data(), uu.data(), n);
  };
  std::vector<double> rmu(n, 0), rls(n, 0);
  squashed_rsample_log_prob_backward(mu.data(), ls.data(), eps.data(), n, 1.0, rmu.data(),
                                     rls.data());
  test::expect_grad_close(mu, rmu, fr, "rsample dmu");
  test::expect_grad_close(ls, rls, fr, "rsample dlog_std");
  // For a narrow distribution at 0, tanh is ~ the identity, so the Monte-Carlo squashed
  // entropy approaches the base Gaussian's (MC std ~ sqrt(n / 2 / samples) = 0.04 here); a
  // wide one is squashed and has a much smaller entropy than its base.
  std::vector<double> m0(n, 0.0), l0(n, std::log(0.01)), l1(n, std::log(3.0));
  double h = squashed_entropy_estimate(m0.data(), l0.data(), n, 2000, rng);
  EXPECT_NEAR(h, gaussian_entropy(l0.data(), n), 0.2);
  double hw = squashed_entropy_estimate(m0.data(), l1.data(), n, 2000, rng);
  EXPECT_LT(hw, gaussian_entropy(l1.data(), n) - 1.0);
  EXPECT_NEAR(squashed_atanh(std::tanh(0.3)), 0.3, 1e-12);
  EXPECT_TRUE(std::isfinite(squashed_atanh(1.0)));
}

TEST(VectorCritic, BackwardMatchesFiniteDifferences) {
  CriticConfig c;
  c.z_dim = 5;
  c.act_dim = 3;
  c.pref_dim = 2;
  c.hidden = 7;
  c.layers = 2;
  VectorCriticT<double> q(c, 3);
  Rng rng(4);
  const int B = 4;
  auto z = test::randn(B * c.z_dim, rng), a = test::randn(B * c.act_dim, rng),
       w = test::randn(B * c.pref_dim, rng), r = test::randn(B * c.pref_dim, rng);
  CriticCache<double> cache;
  q.forward(z.data(), a.data(), w.data(), B, cache);
  ASSERT_EQ(cache.q.size(), static_cast<size_t>(B * c.pref_dim));
  std::vector<double> da(a.size(), 0), dz(z.size(), 0);
  q.zero_grad();
  q.backward(cache, r.data(), da.data(), dz.data());
  auto f = [&] {
    CriticCache<double> c2;
    q.forward(z.data(), a.data(), w.data(), B, c2);
    return test::dot(c2.q, r);
  };
  test::expect_grad_close(a, da, f, "da");
  test::expect_grad_close(z, dz, f, "dz");
  auto& P = q.params();
  std::vector<double> x(P.data(), P.data() + P.size()), g(P.grad(), P.grad() + P.size());
  auto fp = [&] {
    std::copy(x.begin(), x.end(), P.data());
    return f();
  };
  test::expect_grad_close(x, g, fp, "critic params");
  // twin target selection: the critic with the smaller w . Q
  std::vector<double> q1 = {1, 0, 0, 1}, q2 = {0, 1, 2, 2}, ww = {1, 0, 0.5, 0.5};
  EXPECT_EQ(min_scalarised(q1.data(), q2.data(), ww.data(), 2, 2), (std::vector<int>{1, 0}));
  // Polyak averaging into a target copy
  VectorCriticT<double> target(c, 99);
  q.params().polyak_into(target.params(), 1.0);
  EXPECT_EQ(target.params().values(), q.params().values());
}

}  // namespace
}  // namespace sieve::policy
