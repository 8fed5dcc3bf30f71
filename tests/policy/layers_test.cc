// Finite-difference checks of every layer's backward (double precision).
#include "policy/layers.h"

#include <gtest/gtest.h>

#include "fd.h"

namespace sieve::policy {
namespace {
using test::dot;
using test::expect_grad_close;
using test::randn;
using V = std::vector<double>;

TEST(Layers, LinearBackwardMatchesFiniteDifferences) {
  Rng rng(1);
  const int n = 5, in = 7, out = 4;
  V x = randn(n * in, rng), w = randn(out * in, rng), b = randn(out, rng), r = randn(n * out, rng);
  auto f = [&] {
    V y(n * out);
    linear_forward(y.data(), x.data(), w.data(), b.data(), n, in, out);
    return dot(y, r);
  };
  V dx(x.size(), 0), dw(w.size(), 0), db(b.size(), 0);
  linear_backward(dx.data(), dw.data(), db.data(), r.data(), x.data(), w.data(), n, in, out);
  expect_grad_close(x, dx, f, "dx");
  expect_grad_close(w, dw, f, "dw");
  expect_grad_close(b, db, f, "db");
}

TEST(Layers, LayerNormBackwardMatchesFiniteDifferences) {
  Rng rng(2);
  const int n = 70, d = 9;  // n >= 64 exercises the OpenMP path
  V x = randn(n * d, rng), g = randn(d, rng), b = randn(d, rng), r = randn(n * d, rng);
  auto f = [&] {
    V y(n * d), m(n), s(n);
    layernorm_forward(y.data(), m.data(), s.data(), x.data(), g.data(), b.data(), n, d);
    return dot(y, r);
  };
  V y(n * d), m(n), s(n);
  layernorm_forward(y.data(), m.data(), s.data(), x.data(), g.data(), b.data(), n, d);
  V dx(x.size(), 0), dg(d, 0), db(d, 0);
  layernorm_backward(dx.data(), dg.data(), db.data(), r.data(), x.data(), m.data(), s.data(),
                     g.data(), n, d);
  expect_grad_close(x, dx, f, "dx");
  expect_grad_close(g, dg, f, "dg");
  expect_grad_close(b, db, f, "db");
}

TEST(Layers, GeluAndReluBackwardMatchFiniteDifferences) {
  Rng rng(3);
  const size_t n = 50;
  V x = randn(n, rng, 2.0), r = randn(n, rng);
  auto fg = [&] {
    V y(n);
    gelu_forward(y.data(), x.data(), n);
    return dot(y, r);
  };
  V dx(n, 0);
  gelu_backward(dx.data(), r.data(), x.data(), n);
  expect_grad_close(x, dx, fg, "gelu dx");
  auto fr = [&] {
    V y(n);
    relu_forward(y.data(), x.data(), n);
    return dot(y, r);
  };
  V dr(n, 0);
  relu_backward(dr.data(), r.data(), x.data(), n);
  expect_grad_close(x, dr, fr, "relu dx");
}

TEST(Layers, AttentionBackwardMatchesFiniteDifferences) {
  Rng rng(4);
  const int t = 6, d = 8, nh = 2;
  V qkv = randn(t * 3 * d, rng), r = randn(t * d, rng);
  auto f = [&] {
    V y(t * d), att(nh * t * t);
    attention_forward(y.data(), att.data(), qkv.data(), t, d, nh);
    return dot(y, r);
  };
  V y(t * d), att(nh * t * t), dq(qkv.size(), 0), scratch(t * t);
  attention_forward(y.data(), att.data(), qkv.data(), t, d, nh);
  for (int h = 0; h < nh; ++h)
    for (int i = 0; i < t; ++i) {
      double s = 0;
      for (int j = 0; j < t; ++j) s += att[(h * t + i) * t + j];
      EXPECT_NEAR(s, 1.0, 1e-12);
    }
  attention_backward(dq.data(), r.data(), qkv.data(), att.data(), t, d, nh, scratch.data());
  expect_grad_close(qkv, dq, f, "dqkv");
}

TEST(Layers, QueryRowAttentionMatchesFullAttentionRowsAndFiniteDifferences) {
  // Only the last tq rows query (the trimmed last block); keys/values are all t rows.
  Rng rng(14);
  const int t = 7, tq = 3, d = 8, nh = 2;
  V qkv = randn(t * 3 * d, rng), r = randn(tq * d, rng);
  V yfull(t * d), attfull(nh * t * t);
  attention_forward(yfull.data(), attfull.data(), qkv.data(), t, d, nh);
  V y(tq * d), att(nh * tq * t);
  for (int h = 0; h < nh; ++h)
    attention_head_forward(y.data(), att.data() + h * tq * t, qkv.data(), t, d, nh, h, tq);
  for (int i = 0; i < tq * d; ++i) EXPECT_NEAR(y[i], yfull[(t - tq) * d + i], 1e-12);
  auto f = [&] {
    V yy(tq * d), aa(nh * tq * t);
    for (int h = 0; h < nh; ++h)
      attention_head_forward(yy.data(), aa.data() + h * tq * t, qkv.data(), t, d, nh, h, tq);
    return dot(yy, r);
  };
  V dq(qkv.size(), 0), scratch(tq * t);
  for (int h = 0; h < nh; ++h)
    attention_head_backward(dq.data(), r.data(), qkv.data(), att.data() + h * tq * t, t, d, nh, h,
                            scratch.data(), tq);
  expect_grad_close(qkv, dq, f, "dqkv (query rows)");
}

TEST(Layers, L2NormBackwardMatchesFiniteDifferences) {
  Rng rng(5);
  const int n = 4, d = 5;
  V x = randn(n * d, rng), r = randn(n * d, rng);
  auto f = [&] {
    V y(n * d), nr(n);
    l2norm_forward(y.data(), nr.data(), x.data(), n, d);
    return dot(y, r);
  };
  V y(n * d), nr(n), dx(n * d, 0);
  l2norm_forward(y.data(), nr.data(), x.data(), n, d);
  for (int i = 0; i < n; ++i) {
    double s = 0;
    for (int j = 0; j < d; ++j) s += y[i * d + j] * y[i * d + j];
    EXPECT_NEAR(s, 1.0, 1e-12);
  }
  l2norm_backward(dx.data(), r.data(), y.data(), nr.data(), n, d);
  expect_grad_close(x, dx, f, "dx");
}

TEST(Layers, ScorerBackwardMatchesFiniteDifferences) {
  Rng rng(6);
  const int L = 3, N = 7, d = 6, p = 4;
  V xl = randn(L * d, rng), v = randn(N * d, rng), wq = randn(p * d, rng), wk = randn(p * d, rng),
    wg = randn(d, rng), bg = randn(1, rng), r = randn(N, rng);
  auto f = [&] {
    V s(N);
    ScorerCache<double> c;
    scorer_forward(s.data(), c, xl.data(), v.data(), wq.data(), wk.data(), wg.data(), bg.data(), L,
                   N, d, p);
    return dot(s, r);
  };
  V s(N);
  ScorerCache<double> c;
  scorer_forward(s.data(), c, xl.data(), v.data(), wq.data(), wk.data(), wg.data(), bg.data(), L, N,
                 d, p);
  for (double si : s) EXPECT_LE(std::abs(si), 1.0 + 1e-9);  // cosine of unit vectors, pooled
  V dxl(xl.size(), 0), dv(v.size(), 0), dwq(wq.size(), 0), dwk(wk.size(), 0), dwg(d, 0), dbg(1, 0);
  scorer_backward(dxl.data(), dv.data(), dwq.data(), dwk.data(), dwg.data(), dbg.data(), r.data(),
                  c, xl.data(), v.data(), wq.data(), wk.data(), wg.data(), L, N, d, p);
  expect_grad_close(xl, dxl, f, "dxl");
  expect_grad_close(v, dv, f, "dv");
  expect_grad_close(wq, dwq, f, "dwq");
  expect_grad_close(wk, dwk, f, "dwk");
  expect_grad_close(wg, dwg, f, "dwg");
  expect_grad_close(bg, dbg, f, "dbg");
}

TEST(Layers, StraightThroughGradientIsTheSoftmaxGradient) {
  // m_soft = k softmax(s / tau): d(r . m_soft)/ds must equal ste_backward(r).
  Rng rng(7);
  const int N = 9, k = 4;
  const double tau = 0.3;
  V s = randn(N, rng), r = randn(N, rng);
  auto f = [&] {
    V p(N);
    ste_softmax(p.data(), s.data(), N, tau);
    double acc = 0;
    for (int i = 0; i < N; ++i) acc += r[i] * k * p[i];
    return acc;
  };
  V p(N), ds(N, 0);
  ste_softmax(p.data(), s.data(), N, tau);
  ste_backward(ds.data(), r.data(), p.data(), N, k, tau);
  expect_grad_close(s, ds, f, "ds");
}

TEST(Layers, TopKKeepsTheLargestInIndexOrderAndBreaksTiesLow) {
  std::vector<double> s = {0.1, 0.9, 0.5, 0.9, -1.0, 0.7};
  EXPECT_EQ(topk_indices(s.data(), 6, 3), (std::vector<int>{1, 3, 5}));
  EXPECT_EQ(topk_indices(s.data(), 6, 1), (std::vector<int>{1}));  // tie 1 vs 3 -> 1
  EXPECT_EQ(topk_indices(s.data(), 6, 6).size(), 6u);
}

}  // namespace
}  // namespace sieve::policy
