// The layers of the policy, each forward beside its backward (llm.c style). Buffers are
// raw row-major arrays; shapes are in the comments. Every backward ACCUMULATES (+=) into
// its gradient outputs, both parameter and input gradients, so callers zero them first.
// Templated on the scalar (float for use, double for finite-difference tests). Functions
// here are serial and pure: thread-safe on distinct outputs (the policy parallelises over
// the batch, one thread per sub-batch).
#pragma once
#include <algorithm>
#include <cassert>
#include <cmath>
#include <vector>

#include "policy/tensor.h"

namespace sieve::policy {

// ---------------------------------------------------------------------------------------
// Linear: y = x W^T + b.  x (n, in), W (out, in), b (out) or null, y (n, out).
template <typename T>
void linear_forward(T* y, const T* x, const T* w, const T* b, int n, int in, int out) {
  MapR<T> Y(y, n, out);
  Y.noalias() = CMapR<T>(x, n, in) * CMapR<T>(w, out, in).transpose();
  if (b) Y.rowwise() += Eigen::Map<const Eigen::Matrix<T, 1, Eigen::Dynamic>>(b, out);
}
// dx += dy W ; dW += dy^T x ; db += sum_rows dy. Any of dx, dw, db may be null.
// overwrite_dx: dx = dy W instead (saves zeroing a fresh buffer).
template <typename T>
void linear_backward(T* dx, T* dw, T* db, const T* dy, const T* x, const T* w, int n, int in,
                     int out, bool overwrite_dx = false) {
  CMapR<T> dY(dy, n, out);
  if (dx && overwrite_dx)
    MapR<T>(dx, n, in).noalias() = dY * CMapR<T>(w, out, in);
  else if (dx)
    MapR<T>(dx, n, in).noalias() += dY * CMapR<T>(w, out, in);
  if (dw) MapR<T>(dw, out, in).noalias() += dY.transpose() * CMapR<T>(x, n, in);
  if (db) Eigen::Map<Eigen::Matrix<T, 1, Eigen::Dynamic>>(db, out) += dY.colwise().sum();
}

// ---------------------------------------------------------------------------------------
// LayerNorm over the last dim: y = (x - mean) * rstd * g + b.  x, y (n, d); mean, rstd (n).
constexpr double kLayerNormEps = 1e-5;
template <typename T>
void layernorm_forward(T* y, T* mean, T* rstd, const T* x, const T* g, const T* b, int n, int d) {
  for (int i = 0; i < n; ++i) {
    const T* xi = x + static_cast<size_t>(i) * d;
    T m = 0;
    for (int j = 0; j < d; ++j) m += xi[j];
    m /= d;
    T v = 0;
    for (int j = 0; j < d; ++j) v += (xi[j] - m) * (xi[j] - m);
    v /= d;
    T r = T(1) / std::sqrt(v + T(kLayerNormEps));
    T* yi = y + static_cast<size_t>(i) * d;
    for (int j = 0; j < d; ++j) yi[j] = (xi[j] - m) * r * g[j] + b[j];
    mean[i] = m;
    rstd[i] = r;
  }
}
// With xhat = (x - mean) rstd and dxhat = dy * g:
//   dx += rstd * (dxhat - mean(dxhat) - xhat * mean(dxhat * xhat)); dg += dy xhat; db += dy.
template <typename T>
void layernorm_backward(T* dx, T* dg, T* db, const T* dy, const T* x, const T* mean, const T* rstd,
                        const T* g, int n, int d) {
  for (int i = 0; i < n; ++i) {
    const T* xi = x + static_cast<size_t>(i) * d;
    const T* dyi = dy + static_cast<size_t>(i) * d;
    T* dxi = dx + static_cast<size_t>(i) * d;
    T m = mean[i], r = rstd[i];
    T s1 = 0, s2 = 0;
    for (int j = 0; j < d; ++j) {
      T xh = (xi[j] - m) * r;
      T dxh = dyi[j] * g[j];
      s1 += dxh;
      s2 += dxh * xh;
      dg[j] += dyi[j] * xh;
      db[j] += dyi[j];
    }
    s1 /= d;
    s2 /= d;
    for (int j = 0; j < d; ++j) {
      T xh = (xi[j] - m) * r;
      dxi[j] += r * (dyi[j] * g[j] - s1 - xh * s2);
    }
  }
}

// ---------------------------------------------------------------------------------------
// GELU, tanh approximation (PyTorch approximate='tanh'):
//   y = 0.5 x (1 + tanh(c (x + 0.044715 x^3))), c = sqrt(2/pi).
// Vectorised through Eigen's array tanh (exact to a few ulp); the scalar std::tanh loop was
// the single largest cost of a forward pass.
template <typename T>
void gelu_forward(T* y, const T* x, size_t n) {
  using Arr = Eigen::Array<T, Eigen::Dynamic, 1>;
  Eigen::Map<const Arr> X(x, n);
  Eigen::Map<Arr> Y(y, n);
  const T c = T(0.7978845608028654);
  Y = T(0.5) * X * (T(1) + (c * (X + T(0.044715) * X.cube())).tanh());
}
// dy/dx = 0.5 (1 + t) + 0.5 x (1 - t^2) c (1 + 3 * 0.044715 x^2), t = tanh(c (x + 0.044715 x^3)).
// overwrite: dx = ... instead of dx += ...
template <typename T>
void gelu_backward(T* dx, const T* dy, const T* x, size_t n, bool overwrite = false) {
  using Arr = Eigen::Array<T, Eigen::Dynamic, 1>;
  Eigen::Map<const Arr> X(x, n), DY(dy, n);
  Eigen::Map<Arr> DX(dx, n);
  const T c = T(0.7978845608028654);
  const size_t kBlock = 4096;  // bounded temporaries
  for (size_t i0 = 0; i0 < n; i0 += kBlock) {
    size_t m = std::min(kBlock, n - i0);
    auto xs = X.segment(i0, m);
    Arr t = (c * (xs + T(0.044715) * xs.cube())).tanh();
    Arr d = DY.segment(i0, m) * (T(0.5) * (T(1) + t) + T(0.5) * xs * (T(1) - t.square()) * c *
                                                           (T(1) + T(3 * 0.044715) * xs.square()));
    if (overwrite)
      DX.segment(i0, m) = d;
    else
      DX.segment(i0, m) += d;
  }
}

// ReLU on a buffer: y = max(x, 0); backward dx += dy * [x > 0].
template <typename T>
void relu_forward(T* y, const T* x, size_t n) {
  for (size_t i = 0; i < n; ++i) y[i] = x[i] > T(0) ? x[i] : T(0);
}
template <typename T>
void relu_backward(T* dx, const T* dy, const T* x, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (x[i] > T(0)) dx[i] += dy[i];
}

// ---------------------------------------------------------------------------------------
// Bidirectional multi-head self-attention for one sequence (one sample).
//   qkv (t, 3d): [q | k | v], head h uses columns h*dh .. (h+1)*dh of each part.
//   Only the last tq rows act as queries (tq = t: all of them); keys and values are all t rows.
//   att_h (tq, t): softmax(q k^T / sqrt(dh)) of head h, cached for backward.
//   y (tq, d): concatenated head outputs of the query rows (before the output projection).
template <typename T>
void attention_head_forward(T* y, T* att_h, const T* qkv, int t, int d, int nh, int h,
                            int tq = -1) {
  if (tq < 0) tq = t;
  const int dh = d / nh;
  const T scale = T(1) / std::sqrt(static_cast<T>(dh));
  CSMapR<T> Q(qkv + static_cast<size_t>(t - tq) * 3 * d + h * dh, tq, dh,
              Eigen::OuterStride<>(3 * d));
  CSMapR<T> K(qkv + d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  CSMapR<T> V(qkv + 2 * d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  MapR<T> A(att_h, tq, t);
  A.noalias() = (Q * K.transpose()) * scale;
  for (int i = 0; i < tq; ++i) {
    auto row = A.row(i);
    T mx = row.maxCoeff();
    row = (row.array() - mx).exp();
    row /= row.sum();
  }
  SMapR<T> Y(y + h * dh, tq, dh, Eigen::OuterStride<>(d));
  Y.noalias() = A * V;
}
template <typename T>
void attention_forward(T* y, T* att, const T* qkv, int t, int d, int nh) {
  for (int h = 0; h < nh; ++h)
    attention_head_forward(y, att + static_cast<size_t>(h) * t * t, qkv, t, d, nh, h);
}
// dV += A^T dY ; dA = dY V^T ; dS = A * (dA - rowsum(dA * A)) ; dQ += dS K * s ; dK += dS^T Q * s.
// dy (tq, d) for the last tq rows; dqkv (t, 3d). scratch: at least tq*t elements.
template <typename T>
void attention_head_backward(T* dqkv, const T* dy, const T* qkv, const T* att_h, int t, int d,
                             int nh, int h, T* scratch, int tq = -1) {
  if (tq < 0) tq = t;
  const int dh = d / nh;
  const T scale = T(1) / std::sqrt(static_cast<T>(dh));
  const size_t q0 = static_cast<size_t>(t - tq) * 3 * d;
  CSMapR<T> Q(qkv + q0 + h * dh, tq, dh, Eigen::OuterStride<>(3 * d));
  CSMapR<T> K(qkv + d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  CSMapR<T> V(qkv + 2 * d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  SMapR<T> dQ(dqkv + q0 + h * dh, tq, dh, Eigen::OuterStride<>(3 * d));
  SMapR<T> dK(dqkv + d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  SMapR<T> dV(dqkv + 2 * d + h * dh, t, dh, Eigen::OuterStride<>(3 * d));
  CMapR<T> A(att_h, tq, t);
  CSMapR<T> dY(dy + h * dh, tq, dh, Eigen::OuterStride<>(d));
  MapR<T> dS(scratch, tq, t);
  dV.noalias() += A.transpose() * dY;
  dS.noalias() = dY * V.transpose();
  for (int i = 0; i < tq; ++i) {
    T dot = dS.row(i).dot(A.row(i));
    dS.row(i) = A.row(i).cwiseProduct((dS.row(i).array() - dot).matrix()) * scale;
  }
  dQ.noalias() += dS * K;
  dK.noalias() += dS.transpose() * Q;
}
// scratch: at least t*t elements.
template <typename T>
void attention_backward(T* dqkv, const T* dy, const T* qkv, const T* att, int t, int d, int nh,
                        T* scratch) {
  for (int h = 0; h < nh; ++h)
    attention_head_backward(dqkv, dy, qkv, att + static_cast<size_t>(h) * t * t, t, d, nh, h,
                            scratch);
}

// ---------------------------------------------------------------------------------------
// Row-wise L2 normalisation as torch.nn.functional.normalize: y = x / max(|x|, eps).
// norm (n) caches |x|.
constexpr double kL2NormEps = 1e-12;
template <typename T>
void l2norm_forward(T* y, T* norm, const T* x, int n, int d) {
  for (int i = 0; i < n; ++i) {
    const T* xi = x + static_cast<size_t>(i) * d;
    T s = 0;
    for (int j = 0; j < d; ++j) s += xi[j] * xi[j];
    T nr = std::sqrt(s);
    norm[i] = nr;
    T den = std::max(nr, T(kL2NormEps));
    for (int j = 0; j < d; ++j) y[static_cast<size_t>(i) * d + j] = xi[j] / den;
  }
}
// dx += (dy - y (y . dy)) / |x|  (when |x| > eps; otherwise dx += dy / eps).
template <typename T>
void l2norm_backward(T* dx, const T* dy, const T* y, const T* norm, int n, int d) {
  for (int i = 0; i < n; ++i) {
    const T* yi = y + static_cast<size_t>(i) * d;
    const T* dyi = dy + static_cast<size_t>(i) * d;
    T* dxi = dx + static_cast<size_t>(i) * d;
    if (norm[i] > T(kL2NormEps)) {
      T dot = 0;
      for (int j = 0; j < d; ++j) dot += yi[j] * dyi[j];
      for (int j = 0; j < d; ++j) dxi[j] += (dyi[j] - yi[j] * dot) / norm[i];
    } else {
      for (int j = 0; j < d; ++j) dxi[j] += dyi[j] / T(kL2NormEps);
    }
  }
}

// ---------------------------------------------------------------------------------------
// PARL-VLA text-conditioned scoring (Eq. 7-9) for one sample.
//   xl (L, d) instruction embeddings, v (N, d) visual tokens, Wq, Wk (p, d), wg (d), bg (1).
//   q = norm(xl Wq^T) (L, p); k = norm(v Wk^T) (N, p); g = sigmoid(xl wg + bg) (L);
//   qbar = sum_l g_l q_l / (sum_l g_l + eps) (p); s = k qbar (N).
constexpr double kGateEps = 1e-6;
template <typename T>
struct ScorerCache {
  std::vector<T> qp, qn, q, kp, kn, k, g, qbar;
  T gsum = 0;
};
template <typename T>
void scorer_forward(T* s, ScorerCache<T>& c, const T* xl, const T* v, const T* wq, const T* wk,
                    const T* wg, const T* bg, int L, int N, int d, int p) {
  c.qp.resize(static_cast<size_t>(L) * p);
  c.q.resize(c.qp.size());
  c.qn.resize(L);
  c.kp.resize(static_cast<size_t>(N) * p);
  c.k.resize(c.kp.size());
  c.kn.resize(N);
  c.g.resize(L);
  c.qbar.assign(p, T(0));
  if (L > 0) {
    linear_forward<T>(c.qp.data(), xl, wq, nullptr, L, d, p);
    l2norm_forward<T>(c.q.data(), c.qn.data(), c.qp.data(), L, p);
  }
  linear_forward<T>(c.kp.data(), v, wk, nullptr, N, d, p);
  l2norm_forward<T>(c.k.data(), c.kn.data(), c.kp.data(), N, p);
  T gs = 0;
  for (int l = 0; l < L; ++l) {
    T a = bg[0];
    for (int j = 0; j < d; ++j) a += xl[static_cast<size_t>(l) * d + j] * wg[j];
    c.g[l] = T(1) / (T(1) + std::exp(-a));
    gs += c.g[l];
    for (int j = 0; j < p; ++j) c.qbar[j] += c.g[l] * c.q[static_cast<size_t>(l) * p + j];
  }
  c.gsum = gs + T(kGateEps);
  for (int j = 0; j < p; ++j) c.qbar[j] /= c.gsum;
  MapR<T>(s, N, 1).noalias() = CMapR<T>(c.k.data(), N, p) * CMapR<T>(c.qbar.data(), p, 1);
}
// ds (N) -> gradients of xl, v, Wq, Wk, wg, bg (all +=).
//   dk = ds qbar^T ; dqbar = k^T ds ; dq_l = g_l dqbar / G ; dg_l = (q_l - qbar) . dqbar / G.
template <typename T>
void scorer_backward(T* dxl, T* dv, T* dwq, T* dwk, T* dwg, T* dbg, const T* ds,
                     const ScorerCache<T>& c, const T* xl, const T* v, const T* wq, const T* wk,
                     const T* wg, int L, int N, int d, int p) {
  std::vector<T> dk(static_cast<size_t>(N) * p), dkp(static_cast<size_t>(N) * p, T(0));
  MapR<T>(dk.data(), N, p).noalias() = CMapR<T>(ds, N, 1) * CMapR<T>(c.qbar.data(), 1, p);
  l2norm_backward<T>(dkp.data(), dk.data(), c.k.data(), c.kn.data(), N, p);
  linear_backward<T>(dv, dwk, nullptr, dkp.data(), v, wk, N, d, p);
  if (L == 0) return;
  std::vector<T> dqbar(p);
  MapR<T>(dqbar.data(), 1, p).noalias() = CMapR<T>(ds, 1, N) * CMapR<T>(c.k.data(), N, p);
  std::vector<T> dq(static_cast<size_t>(L) * p), dqp(static_cast<size_t>(L) * p, T(0));
  for (int l = 0; l < L; ++l) {
    T dg = 0;
    for (int j = 0; j < p; ++j) {
      dq[static_cast<size_t>(l) * p + j] = c.g[l] * dqbar[j] / c.gsum;
      dg += (c.q[static_cast<size_t>(l) * p + j] - c.qbar[j]) * dqbar[j];
    }
    dg /= c.gsum;
    T da = dg * c.g[l] * (T(1) - c.g[l]);
    dbg[0] += da;
    for (int j = 0; j < d; ++j) {
      dwg[j] += da * xl[static_cast<size_t>(l) * d + j];
      dxl[static_cast<size_t>(l) * d + j] += da * wg[j];
    }
  }
  l2norm_backward<T>(dqp.data(), dq.data(), c.q.data(), c.qn.data(), L, p);
  linear_backward<T>(dxl, dwq, nullptr, dqp.data(), xl, wq, L, d, p);
}

// ---------------------------------------------------------------------------------------
// Straight-through hard top-k (reference §B9 option a). Given perturbed scores st (N):
//   kept = top-k of st (ties to the lower index), returned in ascending index order;
//   p = softmax(st / tau); m_soft = k p; the mask m = m_hard - sg(m_soft) + m_soft equals
//   exactly 1 on kept tokens in the forward pass.
// Backward: with dm (N, zero on dropped tokens), ds_j += (k / tau) p_j (dm_j - sum_i dm_i p_i).
template <typename T>
std::vector<int> topk_indices(const T* st, int N, int k) {
  std::vector<int> idx(N);
  for (int i = 0; i < N; ++i) idx[i] = i;
  std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) { return st[a] > st[b]; });
  idx.resize(k);
  std::sort(idx.begin(), idx.end());
  return idx;
}
template <typename T>
void ste_softmax(T* pr, const T* st, int N, T tau) {
  T mx = st[0];
  for (int i = 1; i < N; ++i) mx = std::max(mx, st[i]);
  T sum = 0;
  for (int i = 0; i < N; ++i) sum += (pr[i] = std::exp((st[i] - mx) / tau));
  for (int i = 0; i < N; ++i) pr[i] /= sum;
}
template <typename T>
void ste_backward(T* ds, const T* dm, const T* pr, int N, int k, T tau) {
  T dot = 0;
  for (int i = 0; i < N; ++i) dot += dm[i] * pr[i];
  for (int i = 0; i < N; ++i) ds[i] += (T(k) / tau) * pr[i] * (dm[i] - dot);
}

}  // namespace sieve::policy
