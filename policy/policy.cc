// The Sieve policy's forward and backward passes. See policy.h for the architecture.
// Packed layout: every sample's sequence occupies consecutive rows of one (rows, d) matrix,
// so the linear layers are single large GEMMs (Eigen spreads them over the cores) while
// attention, scoring and selection run per sample (and per head) in OpenMP loops.
#include "policy/policy.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <stdexcept>

namespace sieve::policy {

// ---------------------------------------------------------------------------------------
// Config

void PolicyConfig::validate() const {
  auto need = [](bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(std::string("PolicyConfig: ") + what);
  };
  need(image_size > 0 && patch_size > 0 && image_size % patch_size == 0,
       "image_size must be a positive multiple of patch_size");
  need(num_views >= 1, "num_views must be >= 1");
  need(d_model > 0 && num_heads > 0 && d_model % num_heads == 0,
       "d_model must be a positive multiple of num_heads");
  need(num_layers >= 0 && mlp_ratio >= 1, "num_layers >= 0 and mlp_ratio >= 1");
  need(vocab_size >= 2, "vocab_size must be >= 2");
  need(max_instr_len >= 0, "max_instr_len must be >= 0");
  need(state_dim >= 1 && action_dim >= 1 && chunk >= 1 && pref_dim >= 1,
       "state_dim, action_dim, chunk, pref_dim must be >= 1");
  need(prune_dim >= 1 && prune_tau > 0, "prune_dim >= 1 and prune_tau > 0");
  need(pref_embed >= 1 && head_hidden1 >= 1 && head_hidden2 >= 1, "head widths must be >= 1");
  need(head == HeadKind::kFilm || head == HeadKind::kConcat, "unknown head kind");
  need(residual_hidden >= 0 && residual_scale > 0 && residual_scale <= 10,
       "residual_hidden must be >= 0 and residual_scale in (0, 10]");
  need(!residual_linear || (residual_hidden > 0 && residual_gain && !residual_task),
       "residual_linear needs a residual gain branch that does not read the bag as an input");
  need(fastv_layer >= 1 && fastv_layer <= std::max(1, num_layers),
       "fastv_layer must be in [1, num_layers]");
}

bool PolicyConfig::operator==(const PolicyConfig& o) const {
  return image_size == o.image_size && patch_size == o.patch_size && num_views == o.num_views &&
         d_model == o.d_model && num_layers == o.num_layers && num_heads == o.num_heads &&
         mlp_ratio == o.mlp_ratio && vocab_size == o.vocab_size &&
         max_instr_len == o.max_instr_len && state_dim == o.state_dim &&
         action_dim == o.action_dim && chunk == o.chunk && pref_dim == o.pref_dim &&
         prune_dim == o.prune_dim && prune_tau == o.prune_tau && head == o.head &&
         pref_embed == o.pref_embed && head_hidden1 == o.head_hidden1 &&
         head_hidden2 == o.head_hidden2 && log_std_init == o.log_std_init &&
         fastv_layer == o.fastv_layer && residual_hidden == o.residual_hidden &&
         (residual_hidden == 0 || (residual_scale == o.residual_scale && residual_gain == o.residual_gain &&
                                   residual_raw_w == o.residual_raw_w && residual_task == o.residual_task &&
                                   residual_task_offset == o.residual_task_offset &&
                                   residual_task_slope == o.residual_task_slope &&
                                   residual_linear == o.residual_linear)) &&
         goal_head == o.goal_head;
}

int PruneConfig::resolve_k(int n) const {
  if (k >= 0) return std::clamp(k, 1, n);
  if (!(keep_ratio > 0.0 && keep_ratio <= 1.0))
    throw std::invalid_argument("PruneConfig: keep_ratio must be in (0, 1]");
  int kk = static_cast<int>(std::floor(keep_ratio * n + 1e-9));
  return std::clamp(kk, 1, n);
}

// ---------------------------------------------------------------------------------------
// Construction and initialisation

template <typename T>
typename PolicyT<T>::Lin PolicyT<T>::add_lin(const std::string& name, int in, int out, bool bias) {
  Lin l;
  l.in = in;
  l.out = out;
  l.w = p_.add(name + ".w", {out, in}, true);
  l.b = bias ? p_.add(name + ".b", {out}, false) : SIZE_MAX;
  return l;
}

template <typename T>
typename PolicyT<T>::LN PolicyT<T>::add_ln(const std::string& name, int d) {
  LN l;
  l.g = p_.add(name + ".g", {d}, false);
  l.b = p_.add(name + ".b", {d}, false);
  return l;
}

template <typename T>
PolicyT<T>::PolicyT(const PolicyConfig& cfg, uint64_t seed) : cfg_(cfg) {
  cfg_.validate();
  const int D = cfg_.d_model;
  patch_ = add_lin("vis.patch", cfg_.patch_dim(), D);
  pos_ = p_.add("vis.pos", {cfg_.patches_per_view(), D}, false);
  view_ = p_.add("vis.view", {cfg_.num_views, D}, false);
  tok_ = p_.add("instr.tok", {cfg_.vocab_size, D}, false);
  ipos_ = p_.add("instr.pos", {std::max(1, cfg_.max_instr_len), D}, false);
  bos_ = p_.add("seq.bos", {D}, false);
  state_ = add_lin("seq.state", cfg_.state_dim, D);
  query_ = p_.add("seq.query", {cfg_.chunk, D}, false);
  wq_ = p_.add("prune.wq", {cfg_.prune_dim, D}, true);
  wk_ = p_.add("prune.wk", {cfg_.prune_dim, D}, true);
  wg_ = p_.add("prune.gate.w", {D}, false);
  bg_ = p_.add("prune.gate.b", {1}, false);
  for (int l = 0; l < cfg_.num_layers; ++l) {
    std::string n = "blocks." + std::to_string(l);
    Block b;
    b.ln1 = add_ln(n + ".ln1", D);
    b.qkv = add_lin(n + ".attn.qkv", D, 3 * D);
    b.proj = add_lin(n + ".attn.proj", D, D);
    b.ln2 = add_ln(n + ".ln2", D);
    b.fc = add_lin(n + ".mlp.fc", D, cfg_.mlp_ratio * D);
    b.fc2 = add_lin(n + ".mlp.proj", cfg_.mlp_ratio * D, D);
    blocks_.push_back(b);
  }
  lnf_ = add_ln("lnf", D);
  const int E = cfg_.pref_embed;
  pe1_ = add_lin("head.pref.fc1", cfg_.pref_dim, E);
  pe2_ = add_lin("head.pref.fc2", E, E);
  int in0 = cfg_.z_dim() + (cfg_.head == HeadKind::kConcat ? E : 0);
  fc0_ = add_lin("head.fc0", in0, cfg_.head_hidden1);
  fc1_ = add_lin("head.fc1", cfg_.head_hidden1, cfg_.head_hidden2);
  out_ = add_lin("head.out", cfg_.head_hidden2, cfg_.act_dim());
  if (cfg_.head == HeadKind::kFilm) {
    film0_ = add_lin("head.film0", E, 2 * cfg_.head_hidden1);
    film1_ = add_lin("head.film1", E, 2 * cfg_.head_hidden2);
  }
  log_std_ = p_.add("head.log_std", {cfg_.act_dim()}, false);
  if (cfg_.residual_hidden > 0) {  // after every other slice: the rest initialise as without it
    if (!cfg_.residual_linear) res0_ = add_lin("head.res0", cfg_.residual_in(), cfg_.residual_hidden);
    res1_ = add_lin("head.res1", cfg_.residual_res1_in(), cfg_.act_dim());
    if (cfg_.residual_task_offset) rtask_ = add_lin("head.res_task", cfg_.vocab_size, cfg_.act_dim(), false);
    if (cfg_.residual_task_slope) rslope_ = add_lin("head.res_slope", cfg_.vocab_size, cfg_.act_dim(), false);
  }
  if (cfg_.goal_head) goal_ = add_lin(kGoalPrefix, cfg_.z_dim(), PolicyConfig::kGoalDim);  // last: the rest as without it
  p_.finalize();
  init(seed);
}

template <typename T>
void PolicyT<T>::init(uint64_t seed) {
  Rng rng(seed);
  auto fill_normal = [&](size_t i, double std) {
    T* p = p_.ptr(i);
    for (size_t j = 0; j < p_.slice(i).size; ++j) p[j] = static_cast<T>(std * rng.normal());
  };
  auto fill_const = [&](size_t i, double v) {
    std::fill(p_.ptr(i), p_.ptr(i) + p_.slice(i).size, static_cast<T>(v));
  };
  const double proj_std = 0.02 / std::sqrt(2.0 * std::max(1, cfg_.num_layers));
  for (size_t i = 0; i < p_.slices().size(); ++i) {
    const auto& s = p_.slice(i);
    const std::string& n = s.name;
    auto ends = [&](const char* suf) {
      size_t m = std::strlen(suf);
      return n.size() >= m && n.compare(n.size() - m, m, suf) == 0;
    };
    if (ends(".g")) {
      fill_const(i, 1.0);
    } else if (ends(".b")) {
      fill_const(i, 0.0);
    } else if (n == "head.log_std") {
      fill_const(i, cfg_.log_std_init);
    } else if (n.rfind("head.film", 0) == 0 || n == "head.res1.w" || n == "head.res_task.w" ||
               n == "head.res_slope.w") {
      fill_const(i, 0.0);  // FiLM generator zero: gamma = 1, beta = 0 exactly; residual zero
    } else if (n.rfind("head.", 0) == 0) {
      double fan_in = static_cast<double>(s.cols());
      fill_normal(i, (n == "head.out.w" ? 0.1 : 1.0) / std::sqrt(fan_in));
    } else if (n == "prune.wq" || n == "prune.wk") {
      fill_normal(i, 1.0 / std::sqrt(static_cast<double>(cfg_.d_model)));
    } else if (ends("attn.proj.w") || ends("mlp.proj.w")) {
      fill_normal(i, proj_std);
    } else {
      fill_normal(i, 0.02);
    }
  }
}

// ---------------------------------------------------------------------------------------
// Forward

template <typename T>
void PolicyT<T>::embed(const PolicyBatch& bt, Activations<T>& a) const {
  const int B = bt.batch, N = cfg_.num_visual(), Np = cfg_.patches_per_view(), D = cfg_.d_model;
  const int S = cfg_.image_size, Ps = cfg_.patch_size, pps = cfg_.patches_per_side();
  const int PD = cfg_.patch_dim(), V = cfg_.num_views;
  const bool u8 = !bt.images_u8.empty();
  a.B = B;
  a.flops = 0;
  // patches (B*N, PD): patch n = view * Np + py * pps + px; element (dy * Ps + dx) * 3 + c
  a.patches.resize(static_cast<size_t>(B) * N * PD);
  for (int bn = 0; bn < B * N; ++bn) {
    int b = bn / N, n = bn % N, v = n / Np, pn = n % Np, py = pn / pps, px = pn % pps;
    T* dst = a.patches.data() + static_cast<size_t>(bn) * PD;
    for (int dy = 0; dy < Ps; ++dy) {
      size_t src = ((static_cast<size_t>(b * V + v) * S + py * Ps + dy) * S + px * Ps) * 3;
      for (int j = 0; j < Ps * 3; ++j) {
        T x = u8 ? static_cast<T>(bt.images_u8[src + j]) / T(255)
                 : static_cast<T>(bt.images_f[src + j]);
        dst[dy * Ps * 3 + j] = x * T(2) - T(1);
      }
    }
  }
  a.vis.resize(static_cast<size_t>(B) * N * D);
  linear_forward<T>(a.vis.data(), a.patches.data(), P(patch_.w), P(patch_.b), B * N, PD, D);
  a.flops += 2.0 * B * N * PD * D;
  for (int bn = 0; bn < B * N; ++bn) {
    int n = bn % N;
    T* dst = a.vis.data() + static_cast<size_t>(bn) * D;
    const T* pe = P(pos_) + static_cast<size_t>(n % Np) * D;
    const T* ve = P(view_) + static_cast<size_t>(n / Np) * D;
    for (int j = 0; j < D; ++j) dst[j] += pe[j] + ve[j];
  }
  // instruction embeddings
  a.instr_off.assign(B + 1, 0);
  a.tok.clear();
  for (int b = 0; b < B; ++b) {
    int L = std::min<int>(static_cast<int>(bt.tokens[b].size()), cfg_.max_instr_len);
    for (int l = 0; l < L; ++l) {
      a.tok.push_back(bt.tokens[b][l]);
    }
    a.instr_off[b + 1] = a.instr_off[b] + L;
  }
  a.instr.resize(a.tok.size() * D);
  for (int b = 0; b < B; ++b)
    for (int r = a.instr_off[b]; r < a.instr_off[b + 1]; ++r) {
      const T* te = P(tok_) + static_cast<size_t>(a.tok[r]) * D;
      const T* pe = P(ipos_) + static_cast<size_t>(r - a.instr_off[b]) * D;
      T* dst = a.instr.data() + static_cast<size_t>(r) * D;
      for (int j = 0; j < D; ++j) dst[j] = te[j] + pe[j];
    }
  a.state.resize(bt.state.size());
  for (size_t i = 0; i < bt.state.size(); ++i) a.state[i] = static_cast<T>(bt.state[i]);
  a.head.w.resize(bt.pref.size());
  for (size_t i = 0; i < bt.pref.size(); ++i) a.head.w[i] = static_cast<T>(bt.pref[i]);
}

template <typename T>
void PolicyT<T>::assemble(Activations<T>& a, std::vector<T>& x) const {
  const int B = a.B, N = cfg_.num_visual(), D = cfg_.d_model, H = cfg_.chunk;
  a.seq_off.assign(B + 1, 0);
  for (int b = 0; b < B; ++b) {
    int L = a.instr_off[b + 1] - a.instr_off[b];
    a.seq_off[b + 1] = a.seq_off[b] + 1 + a.kcount[b] + L + 1 + H;
  }
  std::vector<T> st(static_cast<size_t>(B) * D);
  linear_forward<T>(st.data(), a.state.data(), P(state_.w), P(state_.b), B, cfg_.state_dim, D);
  x.resize(static_cast<size_t>(a.rows()) * D);
  auto row = [&](int r) { return x.data() + static_cast<size_t>(r) * D; };
  for (int b = 0; b < B; ++b) {
    int r = a.seq_off[b];
    std::memcpy(row(r++), P(bos_), sizeof(T) * D);
    for (int n : a.kept[b])  // mask value is exactly 1 (straight-through)
      std::memcpy(row(r++), a.vis.data() + (static_cast<size_t>(b) * N + n) * D, sizeof(T) * D);
    for (int i = a.instr_off[b]; i < a.instr_off[b + 1]; ++i)
      std::memcpy(row(r++), a.instr.data() + static_cast<size_t>(i) * D, sizeof(T) * D);
    std::memcpy(row(r++), st.data() + static_cast<size_t>(b) * D, sizeof(T) * D);
    std::memcpy(row(r), P(query_), sizeof(T) * D * H);
  }
}

template <typename T>
void PolicyT<T>::select_and_assemble(const PolicyBatch& bt, Activations<T>& a,
                                     const std::vector<PruneConfig>& pc) const {
  const int B = a.B, N = cfg_.num_visual(), D = cfg_.d_model, Pd = cfg_.prune_dim;
  a.scores.assign(static_cast<size_t>(B) * N, T(0));
  a.noisy.assign(static_cast<size_t>(B) * N, T(0));
  a.soft.assign(static_cast<size_t>(B) * N, T(0));
  a.scorer.resize(B);
  a.kept.assign(B, {});
  a.kcount.assign(B, 0);
  const T tau = static_cast<T>(cfg_.prune_tau);
  for (int b = 0; b < B; ++b) {
    const PruneConfig& c = pc[b];
    int L = a.instr_off[b + 1] - a.instr_off[b];
    T* s = a.scores.data() + static_cast<size_t>(b) * N;
    T* sn = a.noisy.data() + static_cast<size_t>(b) * N;
    scorer_forward<T>(s, a.scorer[b], a.instr.data() + static_cast<size_t>(a.instr_off[b]) * D,
                      a.vis.data() + static_cast<size_t>(b) * N * D, P(wq_), P(wk_), P(wg_), P(bg_),
                      L, N, D, Pd);
    for (int n = 0; n < N; ++n) {
      T u = 0;
      if (c.noise && c.sigma > 0) u = static_cast<T>(c.sigma * (counter_uniform(c.seed, n) - 0.5));
      sn[n] = s[n] + u;
    }
    int k = c.resolve_k(N);
    a.kept[b] = topk_indices<T>(sn, N, k);
    a.kcount[b] = k;
    ste_softmax<T>(a.soft.data() + static_cast<size_t>(b) * N, sn, N, tau);
  }
  long Lsum = a.instr_off[B];
  a.flops += 2.0 * (static_cast<double>(B) * N + Lsum) * D * Pd + 2.0 * B * N * Pd;
  assemble(a, a.x0);
}

// Runs blocks [l0, l1). The model's last block is trimmed: only the H action-query rows of
// each sample are needed downstream, so it computes keys and values for every row but
// attention outputs, projection, residual and MLP for the query rows alone. Its x2 then
// holds B*H rows.
template <typename T>
void PolicyT<T>::run_blocks(Activations<T>& a, const std::vector<T>& x_in, int l0, int l1) const {
  const int B = a.B, D = cfg_.d_model, NH = cfg_.num_heads, F = cfg_.mlp_ratio * D;
  const int H = cfg_.chunk;
  const int n = a.rows();
  a.layers.resize(cfg_.num_layers);
  for (int l = l0; l < l1; ++l) {
    const Block& bk = blocks_[l];
    LayerActs<T>& la = a.layers[l];
    la.trimmed = (l == cfg_.num_layers - 1);
    const int tq_all = la.trimmed ? H : -1;
    const int nq = la.trimmed ? B * H : n;  // rows after attention
    la.att_off.assign(B + 1, 0);
    double attn_flops = 0;
    for (int b = 0; b < B; ++b) {
      size_t t = a.seq_off[b + 1] - a.seq_off[b];
      size_t tq = la.trimmed ? H : t;
      la.att_off[b + 1] = la.att_off[b] + static_cast<int>(NH * tq * t);
      attn_flops += 4.0 * static_cast<double>(tq) * t * D;
    }
    const T* x = (l == l0) ? x_in.data() : a.layers[l - 1].x2.data();
    const size_t nd = static_cast<size_t>(n) * D, qd = static_cast<size_t>(nq) * D;
    la.ln1.resize(nd);
    la.ln1_mean.resize(n);
    la.ln1_rstd.resize(n);
    la.qkv.resize(3 * nd);
    la.att.resize(la.att_off[B]);
    la.atty.resize(qd);
    la.x1.resize(qd);
    la.ln2.resize(qd);
    la.ln2_mean.resize(nq);
    la.ln2_rstd.resize(nq);
    la.fch.resize(static_cast<size_t>(nq) * F);
    la.fch_gelu.resize(static_cast<size_t>(nq) * F);
    la.x2.resize(qd);
    layernorm_forward<T>(la.ln1.data(), la.ln1_mean.data(), la.ln1_rstd.data(), x, P(bk.ln1.g),
                         P(bk.ln1.b), n, D);
    linear_forward<T>(la.qkv.data(), la.ln1.data(), P(bk.qkv.w), P(bk.qkv.b), n, D, 3 * D);
    for (int b = 0; b < B; ++b) {
      int t = a.seq_off[b + 1] - a.seq_off[b];
      int tq = la.trimmed ? H : t;
      size_t yrow = la.trimmed ? static_cast<size_t>(b) * H : a.seq_off[b];
      for (int h = 0; h < NH; ++h)
        attention_head_forward<T>(la.atty.data() + yrow * D,
                                  la.att.data() + la.att_off[b] + static_cast<size_t>(h) * tq * t,
                                  la.qkv.data() + static_cast<size_t>(a.seq_off[b]) * 3 * D, t, D,
                                  NH, h, tq_all);
    }
    linear_forward<T>(la.x1.data(), la.atty.data(), P(bk.proj.w), P(bk.proj.b), nq, D, D);
    if (la.trimmed) {
      for (int b = 0; b < B; ++b) {
        const T* xr = x + static_cast<size_t>(a.seq_off[b + 1] - H) * D;
        T* dst = la.x1.data() + static_cast<size_t>(b) * H * D;
        for (int i = 0; i < H * D; ++i) dst[i] += xr[i];
      }
    } else {
      for (size_t i = 0; i < nd; ++i) la.x1[i] += x[i];
    }
    layernorm_forward<T>(la.ln2.data(), la.ln2_mean.data(), la.ln2_rstd.data(), la.x1.data(),
                         P(bk.ln2.g), P(bk.ln2.b), nq, D);
    linear_forward<T>(la.fch.data(), la.ln2.data(), P(bk.fc.w), P(bk.fc.b), nq, D, F);
    gelu_forward<T>(la.fch_gelu.data(), la.fch.data(), la.fch.size());
    linear_forward<T>(la.x2.data(), la.fch_gelu.data(), P(bk.fc2.w), P(bk.fc2.b), nq, F, D);
    for (size_t i = 0; i < qd; ++i) la.x2[i] += la.x1[i];
    a.flops += 2.0 * n * D * 3 * D + 2.0 * nq * D * (D + 2 * F) + attn_flops;
  }
}

template <typename T>
void PolicyT<T>::fastv_forward(const PolicyBatch& bt, Activations<T>& a,
                               const std::vector<PruneConfig>& pc) const {
  const int B = a.B, N = cfg_.num_visual(), D = cfg_.d_model, NH = cfg_.num_heads;
  const int K = cfg_.fastv_layer;
  a.kept.assign(B, {});
  a.kcount.assign(B, N);
  for (int b = 0; b < B; ++b)
    for (int n = 0; n < N; ++n) a.kept[b].push_back(n);
  assemble(a, a.x0);
  run_blocks(a, a.x0, 0, K);
  // score = head-mean attention of the last token onto the visual tokens (rows 1..N)
  a.scores.assign(static_cast<size_t>(B) * N, T(0));
  const LayerActs<T>& la = a.layers[K - 1];
  for (int b = 0; b < B; ++b) {
    int t = a.seq_off[b + 1] - a.seq_off[b];
    for (int h = 0; h < NH; ++h) {
      const T* A = la.att.data() + la.att_off[b] + static_cast<size_t>(h) * t * t +
                   static_cast<size_t>(t - 1) * t;
      for (int n = 0; n < N; ++n) a.scores[static_cast<size_t>(b) * N + n] += A[1 + n] / T(NH);
    }
  }
  a.noisy = a.scores;
  std::vector<int> old_off = a.seq_off;
  for (int b = 0; b < B; ++b) {
    int k = pc[b].resolve_k(N);
    a.kept[b] = topk_indices<T>(a.scores.data() + static_cast<size_t>(b) * N, N, k);
    a.kcount[b] = k;
  }
  // gather the surviving rows of layer K-1's output: BOS, kept, everything after visual
  std::vector<T> xk;
  std::vector<int> new_off(B + 1, 0);
  for (int b = 0; b < B; ++b)
    new_off[b + 1] = new_off[b] + (old_off[b + 1] - old_off[b]) - N + a.kcount[b];
  xk.resize(static_cast<size_t>(new_off[B]) * D);
  for (int b = 0; b < B; ++b) {
    std::vector<int> src = {old_off[b]};
    for (int n : a.kept[b]) src.push_back(old_off[b] + 1 + n);
    for (int r = old_off[b] + 1 + N; r < old_off[b + 1]; ++r) src.push_back(r);
    for (size_t i = 0; i < src.size(); ++i)
      std::memcpy(xk.data() + (static_cast<size_t>(new_off[b]) + i) * D,
                  la.x2.data() + static_cast<size_t>(src[i]) * D, sizeof(T) * D);
  }
  a.seq_off = new_off;
  run_blocks(a, xk, K, cfg_.num_layers);  // K < num_layers (checked)
}

template <typename T>
void PolicyT<T>::forward_serial(const PolicyBatch& bt, Activations<T>& a) const {
  embed(bt, a);
  const int B = a.B, D = cfg_.d_model, H = cfg_.chunk;
  std::vector<PruneConfig> pc(B);
  for (int b = 0; b < B; ++b) pc[b] = bt.prune.size() == 1 ? bt.prune[0] : bt.prune[b];
  a.fastv = pc[0].ranking == Ranking::kFastV;
  if (a.fastv) {
    fastv_forward(bt, a, pc);
  } else {
    select_and_assemble(bt, a, pc);
    run_blocks(a, a.x0, 0, cfg_.num_layers);
  }
  // final LN over the H action-query rows only -> z (B*H, d) == (B, H*d)
  a.zq.resize(static_cast<size_t>(B) * H * D);
  if (cfg_.num_layers > 0) {
    a.zq = a.layers.back().x2;  // the trimmed last block outputs the query rows only
  } else {
    for (int b = 0; b < B; ++b)
      std::memcpy(a.zq.data() + static_cast<size_t>(b) * H * D,
                  a.x0.data() + static_cast<size_t>(a.seq_off[b + 1] - H) * D, sizeof(T) * H * D);
  }
  a.lnf_mean.resize(static_cast<size_t>(B) * H);
  a.lnf_rstd.resize(static_cast<size_t>(B) * H);
  a.head.z.resize(a.zq.size());
  layernorm_forward<T>(a.head.z.data(), a.lnf_mean.data(), a.lnf_rstd.data(), a.zq.data(),
                       P(lnf_.g), P(lnf_.b), B * H, D);
  std::vector<T> w = a.head.w;  // head_forward overwrites the cache
  std::vector<T> z = a.head.z;
  std::vector<T> task;  // the instructions' bags, for a branch that reads them
  if (cfg_.reads_task())
    for (int b = 0; b < B; ++b) {
      const std::vector<float> bag = instruction_bag(bt.tokens[b], cfg_);
      task.insert(task.end(), bag.begin(), bag.end());
    }
  head_forward(z.data(), w.data(), B, a.head, task.empty() ? nullptr : task.data());
  a.flops +=
      2.0 * B *
      (cfg_.pref_dim * cfg_.pref_embed + cfg_.pref_embed * cfg_.pref_embed +
       (cfg_.head == HeadKind::kFilm ? cfg_.pref_embed * 2 * (cfg_.head_hidden1 + cfg_.head_hidden2)
                                     : cfg_.pref_embed * cfg_.head_hidden1) +
       cfg_.z_dim() * cfg_.head_hidden1 + cfg_.head_hidden1 * cfg_.head_hidden2 +
       cfg_.head_hidden2 * cfg_.act_dim() +
       (cfg_.residual_hidden == 0 ? 0
                                  : (cfg_.residual_linear ? 0 : cfg_.residual_hidden * cfg_.residual_in()) +
                                        cfg_.residual_res1_in() * cfg_.act_dim()));
}

template <typename T>
void PolicyT<T>::check_batch(const PolicyBatch& bt) const {
  const int B = bt.batch, V = cfg_.num_views, S = cfg_.image_size;
  if (B <= 0) throw std::invalid_argument("PolicyBatch: batch must be > 0");
  const size_t npix = static_cast<size_t>(B) * V * S * S * 3;
  const bool u8 = !bt.images_u8.empty();
  if (u8 == !bt.images_f.empty())
    throw std::invalid_argument("PolicyBatch: exactly one of images_u8 / images_f must be set");
  if ((u8 ? bt.images_u8.size() : bt.images_f.size()) != npix)
    throw std::invalid_argument(
        "PolicyBatch: images must be (B, views, S, S, 3) = " + std::to_string(npix) + " values");
  if (static_cast<int>(bt.tokens.size()) != B)
    throw std::invalid_argument("PolicyBatch: tokens must have one list per sample");
  for (auto& t : bt.tokens)
    for (int32_t id : t)
      if (id < 0 || id >= cfg_.vocab_size)
        throw std::invalid_argument("PolicyBatch: token id " + std::to_string(id) +
                                    " outside the vocabulary of " +
                                    std::to_string(cfg_.vocab_size));
  if (bt.state.size() != static_cast<size_t>(B) * cfg_.state_dim)
    throw std::invalid_argument("PolicyBatch: state must be (B, state_dim)");
  if (bt.pref.size() != static_cast<size_t>(B) * cfg_.pref_dim)
    throw std::invalid_argument("PolicyBatch: pref must be (B, pref_dim)");
  if (bt.prune.size() != 1 && static_cast<int>(bt.prune.size()) != B)
    throw std::invalid_argument("PolicyBatch: prune must have 1 or B entries");
  for (auto& p : bt.prune) {
    p.resolve_k(cfg_.num_visual());  // throws on a bad ratio
    if (p.ranking != bt.prune[0].ranking)
      throw std::invalid_argument("PolicyBatch: all samples must use the same ranking");
    if (p.ranking == Ranking::kFastV && cfg_.fastv_layer >= cfg_.num_layers)
      throw std::invalid_argument("FastV ranking needs fastv_layer < num_layers");
  }
}

PolicyBatch slice_batch(const PolicyBatch& bt, int b0, int b1) {
  const size_t B = static_cast<size_t>(std::max(1, bt.batch));
  const size_t img = (bt.images_u8.empty() ? bt.images_f.size() : bt.images_u8.size()) / B;
  const int sd = static_cast<int>(bt.state.size() / B), kd = static_cast<int>(bt.pref.size() / B);
  PolicyBatch s;
  s.batch = b1 - b0;
  if (!bt.images_u8.empty())
    s.images_u8.assign(bt.images_u8.begin() + b0 * img, bt.images_u8.begin() + b1 * img);
  else
    s.images_f.assign(bt.images_f.begin() + b0 * img, bt.images_f.begin() + b1 * img);
  s.tokens.assign(bt.tokens.begin() + b0, bt.tokens.begin() + b1);
  s.state.assign(bt.state.begin() + static_cast<size_t>(b0) * sd,
                 bt.state.begin() + static_cast<size_t>(b1) * sd);
  s.pref.assign(bt.pref.begin() + static_cast<size_t>(b0) * kd,
                bt.pref.begin() + static_cast<size_t>(b1) * kd);
  if (bt.prune.size() == 1)
    s.prune = bt.prune;
  else
    s.prune.assign(bt.prune.begin() + b0, bt.prune.begin() + b1);
  return s;
}

std::vector<float> instruction_bag(const std::vector<int32_t>& tokens, const PolicyConfig& c) {
  std::vector<float> bag(c.vocab_size, 0.f);
  const size_t L = std::min<size_t>(tokens.size(), static_cast<size_t>(std::max(0, c.max_instr_len)));
  for (size_t l = 0; l < L; ++l) {
    if (tokens[l] < 0 || tokens[l] >= c.vocab_size)
      throw std::invalid_argument("instruction_bag: token id " + std::to_string(tokens[l]) + " outside the vocabulary of " +
                                  std::to_string(c.vocab_size));
    bag[tokens[l]] = 1.f;
  }
  return bag;
}

namespace {
template <typename T>
std::vector<T> slice_rows(const std::vector<T>& v, int b0, int b1, size_t width) {
  if (v.empty()) return {};
  return std::vector<T>(v.begin() + b0 * width, v.begin() + b1 * width);
}
}  // namespace

template <typename T>
PolicyOutput<T> PolicyT<T>::forward(const PolicyBatch& bt, Activations<T>& a) const {
  check_batch(bt);
  const int B = bt.batch, N = cfg_.num_visual();
  // Data parallel: one contiguous sub-batch per thread, each run serially (single-threaded
  // GEMMs), so threads meet only once per pass -- robust when cores are shared.
  const int nt = std::max(1, std::min(B, a.batch_parts > 0 ? a.batch_parts : omp_get_max_threads()));
  const int threads = std::max(1, std::min(nt, omp_get_max_threads()));
  a.B = B;
  a.parts.resize(nt);
  a.part_off.assign(nt + 1, 0);
  for (int t = 0; t < nt; ++t) a.part_off[t + 1] = a.part_off[t] + B / nt + (t < B % nt ? 1 : 0);
  if (nt == 1) {
    forward_serial(bt, a.parts[0]);
  } else {
    std::vector<PolicyBatch> subs(nt);
    for (int t = 0; t < nt; ++t) subs[t] = slice_batch(bt, a.part_off[t], a.part_off[t + 1]);
    std::exception_ptr err;
#pragma omp parallel for num_threads(threads) schedule(static, 1)
    for (int t = 0; t < nt; ++t) {
      try {
        forward_serial(subs[t], a.parts[t]);
      } catch (...) {
#pragma omp critical
        err = std::current_exception();
      }
    }
    if (err) std::rethrow_exception(err);
  }
  PolicyOutput<T> out;
  out.B = B;
  out.log_std.assign(P(log_std_), P(log_std_) + cfg_.act_dim());
  a.flops = 0;
  a.fastv = a.parts[0].fastv;
  for (auto& pa : a.parts) {
    a.flops += pa.flops;
    out.mean.insert(out.mean.end(), pa.head.mean.begin(), pa.head.mean.end());
    out.mu.insert(out.mu.end(), pa.head.mu.begin(), pa.head.mu.end());
    out.z.insert(out.z.end(), pa.head.z.begin(), pa.head.z.end());
    out.kept.insert(out.kept.end(), pa.kept.begin(), pa.kept.end());
    for (int b = 0; b < pa.B; ++b)
      out.scores.emplace_back(pa.scores.begin() + static_cast<size_t>(b) * N,
                              pa.scores.begin() + static_cast<size_t>(b + 1) * N);
  }
  if (cfg_.goal_head) {
    out.goal.resize(static_cast<size_t>(B) * PolicyConfig::kGoalDim);
    linear_forward<T>(out.goal.data(), out.z.data(), P(goal_.w), P(goal_.b), B, cfg_.z_dim(), PolicyConfig::kGoalDim);
  }
  return out;
}

template <typename T>
void PolicyT<T>::backward(const Activations<T>& a, const OutputGrad<T>& g, bool straight_through) {
  if (a.parts.empty()) throw std::logic_error("Policy::backward: no forward pass recorded");
  if (a.fastv) throw std::logic_error("Policy::backward: FastV ranking is evaluation-only");
  const int B = a.B, A = cfg_.act_dim(), Z = cfg_.z_dim();
  auto check = [&](const std::vector<T>& v, size_t sz, const char* what) {
    if (!v.empty() && v.size() != sz)
      throw std::invalid_argument(std::string("OutputGrad: wrong size of ") + what);
  };
  check(g.d_mean, static_cast<size_t>(B) * A, "d_mean");
  check(g.d_mu, static_cast<size_t>(B) * A, "d_mu");
  check(g.d_log_std, static_cast<size_t>(A), "d_log_std");
  check(g.d_z, static_cast<size_t>(B) * Z, "d_z");
  check(g.d_goal, static_cast<size_t>(B) * PolicyConfig::kGoalDim, "d_goal");
  if (!g.d_goal.empty()) {  // the goal head first: it adds to what z receives
    if (!cfg_.goal_head) throw std::invalid_argument("OutputGrad: d_goal for a policy without a goal head");
    std::vector<T> z;
    for (const auto& pa : a.parts) z.insert(z.end(), pa.head.z.begin(), pa.head.z.end());
    OutputGrad<T> g2 = g;
    g2.d_goal.clear();
    if (g2.d_z.empty()) g2.d_z.assign(static_cast<size_t>(B) * Z, T(0));
    linear_backward<T>(g2.d_z.data(), G(p_.grad(), goal_.w), G(p_.grad(), goal_.b), g.d_goal.data(), z.data(),
                       P(goal_.w), B, Z, PolicyConfig::kGoalDim);
    backward(a, g2, straight_through);
    return;
  }
  if (!g.d_log_std.empty())
    for (int i = 0; i < A; ++i) p_.gptr(log_std_)[i] += g.d_log_std[i];
  const int nt = static_cast<int>(a.parts.size());
  if (nt == 1) {
    backward_serial(a.parts[0], g, straight_through, p_.grad());
    return;
  }
  std::vector<OutputGrad<T>> gs(nt);
  for (int t = 0; t < nt; ++t) {
    int b0 = a.part_off[t], b1 = a.part_off[t + 1];
    gs[t].d_mean = slice_rows(g.d_mean, b0, b1, A);
    gs[t].d_mu = slice_rows(g.d_mu, b0, b1, A);
    gs[t].d_z = slice_rows(g.d_z, b0, b1, Z);
  }
  // part 0 accumulates into the gradient buffer, the others into scratch copies that are
  // then added in part order, each thread summing a disjoint range (deterministic, and the
  // same bits for any thread count).
  a.grad_parts.resize(nt - 1);
  const size_t np = p_.size();
  const int threads = std::max(1, std::min(nt, omp_get_max_threads()));
  std::exception_ptr err;
#pragma omp parallel num_threads(threads)
  {
#pragma omp for schedule(static, 1)
    for (int t = 0; t < nt; ++t) {
      try {
        T* gb = p_.grad();
        if (t > 0) {
          a.grad_parts[t - 1].assign(np, T(0));
          gb = a.grad_parts[t - 1].data();
        }
        backward_serial(a.parts[t], gs[t], straight_through, gb);
      } catch (...) {
#pragma omp critical
        err = std::current_exception();
      }
    }
    // (the loop's implied barrier: every part is done)
    const int t = omp_get_thread_num(), nth = omp_get_num_threads();
    size_t i0 = np * t / nth, i1 = np * (t + 1) / nth;
    T* dst = p_.grad();
    for (int j = 0; j < nt - 1; ++j) {
      const T* src = a.grad_parts[j].data();
      for (size_t i = i0; i < i1; ++i) dst[i] += src[i];
    }
  }
  if (err) std::rethrow_exception(err);
}

// ---------------------------------------------------------------------------------------
// Head: preference encoder, FiLM (or concatenation) MLP, tanh.

template <typename T>
void PolicyT<T>::head_forward(const T* z, const T* w, int B, HeadCache<T>& c, const T* task) const {
  const bool reads_task = cfg_.reads_task();
  if (reads_task != (task != nullptr))
    throw std::invalid_argument(reads_task ? "head_forward: this residual branch reads the instructions' bags; none given"
                                           : "head_forward: instruction bags given to a head that does not read them");
  const int E = cfg_.pref_embed, d1 = cfg_.head_hidden1, d2 = cfg_.head_hidden2;
  const int Z = cfg_.z_dim(), A = cfg_.act_dim(), K = cfg_.pref_dim;
  const bool film = cfg_.head == HeadKind::kFilm;
  c.B = B;
  c.z.assign(z, z + static_cast<size_t>(B) * Z);
  c.w.assign(w, w + static_cast<size_t>(B) * K);
  c.e1p.resize(static_cast<size_t>(B) * E);
  c.e1.resize(c.e1p.size());
  c.e.resize(c.e1p.size());
  linear_forward<T>(c.e1p.data(), c.w.data(), P(pe1_.w), P(pe1_.b), B, K, E);
  relu_forward<T>(c.e1.data(), c.e1p.data(), c.e1p.size());
  linear_forward<T>(c.e.data(), c.e1.data(), P(pe2_.w), P(pe2_.b), B, E, E);
  const T* in0 = c.z.data();
  int in0_dim = Z;
  if (!film) {  // concatenation variant: fc0 sees [z, e]
    in0_dim = Z + E;
    c.in0.resize(static_cast<size_t>(B) * in0_dim);
    for (int b = 0; b < B; ++b) {
      std::memcpy(c.in0.data() + static_cast<size_t>(b) * in0_dim,
                  c.z.data() + static_cast<size_t>(b) * Z, sizeof(T) * Z);
      std::memcpy(c.in0.data() + static_cast<size_t>(b) * in0_dim + Z,
                  c.e.data() + static_cast<size_t>(b) * E, sizeof(T) * E);
    }
    in0 = c.in0.data();
  }
  c.h0.resize(static_cast<size_t>(B) * d1);
  c.t0.resize(c.h0.size());
  c.r0.resize(c.h0.size());
  c.h1.resize(static_cast<size_t>(B) * d2);
  c.t1.resize(c.h1.size());
  c.r1.resize(c.h1.size());
  linear_forward<T>(c.h0.data(), in0, P(fc0_.w), P(fc0_.b), B, in0_dim, d1);
  // FiLM: t = (1 + dgamma) * h + beta, [dgamma | beta] = film(e)
  auto film_apply = [&](std::vector<T>& f, const Lin& fl, const std::vector<T>& h,
                        std::vector<T>& t, int d) {
    if (!film) {
      t = h;
      return;
    }
    f.resize(static_cast<size_t>(B) * 2 * d);
    linear_forward<T>(f.data(), c.e.data(), P(fl.w), P(fl.b), B, E, 2 * d);
    for (int b = 0; b < B; ++b)
      for (int j = 0; j < d; ++j) {
        size_t i = static_cast<size_t>(b) * d + j;
        const T* fb = f.data() + static_cast<size_t>(b) * 2 * d;
        t[i] = (T(1) + fb[j]) * h[i] + fb[d + j];
      }
  };
  film_apply(c.f0, film0_, c.h0, c.t0, d1);
  relu_forward<T>(c.r0.data(), c.t0.data(), c.t0.size());
  linear_forward<T>(c.h1.data(), c.r0.data(), P(fc1_.w), P(fc1_.b), B, d1, d2);
  film_apply(c.f1, film1_, c.h1, c.t1, d2);
  relu_forward<T>(c.r1.data(), c.t1.data(), c.t1.size());
  c.mu.resize(static_cast<size_t>(B) * A);
  c.mean.resize(c.mu.size());
  linear_forward<T>(c.mu.data(), c.r1.data(), P(out_.w), P(out_.b), B, d2, A);
  // The branch: r = tanh(res1(relu(res0(in)))) on in = [z, e] (a gain: [e]), with w appended when it
  // reads the raw preference and the instruction's bag after that when it reads the task; then
  // mu += scale * r, or for a gain mu *= 1 + scale * r. A linear branch has no res0: res1 reads w.
  if (cfg_.residual_hidden > 0) {
    const int R = cfg_.residual_res1_in();
    c.ro.resize(c.mu.size());
    if (cfg_.residual_linear) {
      c.rh = c.w;
    } else {
      const int I = cfg_.residual_in(), Zi = cfg_.residual_z_in(), Wi = cfg_.residual_raw_w ? K : 0;
      const int Ti = cfg_.residual_task_in();
      c.rin.resize(static_cast<size_t>(B) * I);
      for (int b = 0; b < B; ++b) {
        T* dst = c.rin.data() + static_cast<size_t>(b) * I;
        if (Zi) std::memcpy(dst, c.z.data() + static_cast<size_t>(b) * Z, sizeof(T) * Z);
        std::memcpy(dst + Zi, c.e.data() + static_cast<size_t>(b) * E, sizeof(T) * E);
        if (Wi) std::memcpy(dst + Zi + E, c.w.data() + static_cast<size_t>(b) * K, sizeof(T) * K);
        if (Ti) std::memcpy(dst + Zi + E + Wi, task + static_cast<size_t>(b) * Ti, sizeof(T) * Ti);
      }
      c.rh_pre.resize(static_cast<size_t>(B) * R);
      c.rh.resize(c.rh_pre.size());
      linear_forward<T>(c.rh_pre.data(), c.rin.data(), P(res0_.w), P(res0_.b), B, I, R);
      relu_forward<T>(c.rh.data(), c.rh_pre.data(), c.rh.size());
    }
    const int V = cfg_.vocab_size;
    if (cfg_.residual_task_offset || cfg_.residual_task_slope) c.tin.assign(task, task + static_cast<size_t>(B) * V);
    if (cfg_.residual_task_slope) {  // res1.w h scaled by 1 + res_slope(t) (linear: + w_eff res_slope(t)), then res1's bias
      c.ru.resize(c.ro.size());
      c.rs.resize(c.ro.size());
      linear_forward<T>(c.ru.data(), c.rh.data(), P(res1_.w), nullptr, B, R, A);
      linear_forward<T>(c.rs.data(), c.tin.data(), P(rslope_.w), nullptr, B, V, A);
      const T* bias = P(res1_.b);
      for (size_t i = 0; i < c.ro.size(); ++i)
        c.ro[i] = (cfg_.residual_linear ? c.ru[i] + c.w[i / A * K] * c.rs[i] : c.ru[i] * (T(1) + c.rs[i])) + bias[i % A];
    } else {
      linear_forward<T>(c.ro.data(), c.rh.data(), P(res1_.w), P(res1_.b), B, R, A);
    }
    if (cfg_.residual_task_offset) {  // + rtask(t): the task's offset, before the tanh
      std::vector<T> off(c.ro.size());
      linear_forward<T>(off.data(), c.tin.data(), P(rtask_.w), nullptr, B, V, A);
      for (size_t i = 0; i < off.size(); ++i) c.ro[i] += off[i];
    }
    const T s = static_cast<T>(cfg_.residual_scale);
    c.mub = c.mu;
    for (size_t i = 0; i < c.mu.size(); ++i) {
      c.ro[i] = std::tanh(c.ro[i]);
      c.mu[i] = cfg_.residual_gain ? c.mub[i] * (T(1) + s * c.ro[i]) : c.mub[i] + s * c.ro[i];
    }
  }
  for (size_t i = 0; i < c.mu.size(); ++i) c.mean[i] = std::tanh(c.mu[i]);
}

template <typename T>
void PolicyT<T>::head_backward(const HeadCache<T>& c, const T* d_mu, const T* d_mean, T* dz, const T* d_res_pre) {
  if (d_res_pre && cfg_.residual_hidden == 0) throw std::invalid_argument("head_backward: d_res_pre without a residual branch");
  head_backward_impl(c, d_mu, d_mean, dz, p_.grad(), d_res_pre);
}

template <typename T>
void PolicyT<T>::head_backward_impl(const HeadCache<T>& c, const T* d_mu, const T* d_mean, T* dz,
                                    T* gb, const T* d_res_pre) const {
  const int B = c.B, E = cfg_.pref_embed, d1 = cfg_.head_hidden1, d2 = cfg_.head_hidden2;
  const int Z = cfg_.z_dim(), A = cfg_.act_dim(), K = cfg_.pref_dim;
  const bool film = cfg_.head == HeadKind::kFilm;
  // dmu = d_mu + d_mean * (1 - tanh^2)
  std::vector<T> dmu(static_cast<size_t>(B) * A, T(0));
  for (size_t i = 0; i < dmu.size(); ++i) {
    if (d_mu) dmu[i] += d_mu[i];
    if (d_mean) dmu[i] += d_mean[i] * (T(1) - c.mean[i] * c.mean[i]);
  }
  std::vector<T> de(static_cast<size_t>(B) * E, T(0));
  if (cfg_.residual_hidden > 0) {  // the residual branch first: it sets what the head's mu gets
    const int R = cfg_.residual_res1_in();
    const T s = static_cast<T>(cfg_.residual_scale);
    const int I = cfg_.residual_in(), Zi = cfg_.residual_z_in();
    std::vector<T> dro(dmu.size()), drh(static_cast<size_t>(B) * R, T(0)), drh_pre(drh.size(), T(0));
    for (size_t i = 0; i < dmu.size(); ++i) {  // d ro = dmu * scale * (1 - ro^2) (times mu_head for a gain)
      dro[i] = dmu[i] * s * (T(1) - c.ro[i] * c.ro[i]) * (cfg_.residual_gain ? c.mub[i] : T(1));
      if (cfg_.residual_gain) dmu[i] *= T(1) + s * c.ro[i];  // what reaches the head's own mu
      if (d_res_pre) dro[i] += d_res_pre[i];
    }
    T* drh_in = cfg_.residual_linear ? nullptr : drh.data();  // a linear branch's res1 reads w: nothing flows past it
    if (cfg_.residual_task_slope) {  // ro = ru (1 + rs) + b: du = dro (1 + rs), drs = dro ru (linear: du = dro, drs = dro w_eff)
      std::vector<T> du(dro.size()), ds(dro.size());
      T* db = G(gb, res1_.b);
      for (size_t i = 0; i < dro.size(); ++i) {
        du[i] = cfg_.residual_linear ? dro[i] : dro[i] * (T(1) + c.rs[i]);
        ds[i] = dro[i] * (cfg_.residual_linear ? c.w[i / A * K] : c.ru[i]);
        db[i % A] += dro[i];
      }
      linear_backward<T>(drh_in, G(gb, res1_.w), nullptr, du.data(), c.rh.data(), P(res1_.w), B, R, A);
      linear_backward<T>(nullptr, G(gb, rslope_.w), nullptr, ds.data(), c.tin.data(), P(rslope_.w), B, cfg_.vocab_size, A);
    } else {
      linear_backward<T>(drh_in, G(gb, res1_.w), G(gb, res1_.b), dro.data(), c.rh.data(), P(res1_.w), B, R, A);
    }
    if (cfg_.residual_task_offset)  // the bags are inputs: rtask's weights alone get a gradient
      linear_backward<T>(nullptr, G(gb, rtask_.w), nullptr, dro.data(), c.tin.data(), P(rtask_.w), B, cfg_.vocab_size, A);
    if (!cfg_.residual_linear) {  // a linear branch's res1 read w, an input: no gradient past it
      relu_backward<T>(drh_pre.data(), drh.data(), c.rh_pre.data(), drh.size());
      std::vector<T> drin(static_cast<size_t>(B) * I, T(0));
      linear_backward<T>(drin.data(), G(gb, res0_.w), G(gb, res0_.b), drh_pre.data(), c.rin.data(), P(res0_.w), B,
                         I, R);
      for (int b = 0; b < B; ++b) {
        const T* src = drin.data() + static_cast<size_t>(b) * I;
        if (dz && Zi)
          for (int j = 0; j < Z; ++j) dz[static_cast<size_t>(b) * Z + j] += src[j];
        for (int j = 0; j < E; ++j) de[static_cast<size_t>(b) * E + j] += src[Zi + j];  // w and t are inputs: no gradient
      }
    }
  }
  std::vector<T> dr1(static_cast<size_t>(B) * d2, T(0)), dt1(dr1.size(), T(0));
  linear_backward<T>(dr1.data(), G(gb, out_.w), G(gb, out_.b), dmu.data(), c.r1.data(), P(out_.w),
                     B, d2, A);
  relu_backward<T>(dt1.data(), dr1.data(), c.t1.data(), dt1.size());
  // FiLM backward: dh = dt * (1 + dgamma); d dgamma = dt * h; d beta = dt
  auto film_back = [&](const std::vector<T>& f, const Lin& fl, const std::vector<T>& h,
                       const std::vector<T>& dt, std::vector<T>& dh, int d) {
    if (!film) {
      dh = dt;
      return;
    }
    dh.assign(dt.size(), T(0));
    std::vector<T> df(static_cast<size_t>(B) * 2 * d);
    for (int b = 0; b < B; ++b)
      for (int j = 0; j < d; ++j) {
        size_t i = static_cast<size_t>(b) * d + j;
        const T* fb = f.data() + static_cast<size_t>(b) * 2 * d;
        T* dfb = df.data() + static_cast<size_t>(b) * 2 * d;
        dh[i] = dt[i] * (T(1) + fb[j]);
        dfb[j] = dt[i] * h[i];
        dfb[d + j] = dt[i];
      }
    linear_backward<T>(de.data(), G(gb, fl.w), G(gb, fl.b), df.data(), c.e.data(), P(fl.w), B, E,
                       2 * d);
  };
  std::vector<T> dh1, dh0;
  film_back(c.f1, film1_, c.h1, dt1, dh1, d2);
  std::vector<T> dr0(static_cast<size_t>(B) * d1, T(0)), dt0(dr0.size(), T(0));
  linear_backward<T>(dr0.data(), G(gb, fc1_.w), G(gb, fc1_.b), dh1.data(), c.r0.data(), P(fc1_.w),
                     B, d1, d2);
  relu_backward<T>(dt0.data(), dr0.data(), c.t0.data(), dt0.size());
  film_back(c.f0, film0_, c.h0, dt0, dh0, d1);
  if (film) {
    linear_backward<T>(dz, G(gb, fc0_.w), G(gb, fc0_.b), dh0.data(), c.z.data(), P(fc0_.w), B, Z,
                       d1);
  } else {
    const int in0 = Z + E;
    std::vector<T> din(static_cast<size_t>(B) * in0, T(0));
    linear_backward<T>(din.data(), G(gb, fc0_.w), G(gb, fc0_.b), dh0.data(), c.in0.data(),
                       P(fc0_.w), B, in0, d1);
    for (int b = 0; b < B; ++b) {
      const T* src = din.data() + static_cast<size_t>(b) * in0;
      if (dz)
        for (int j = 0; j < Z; ++j) dz[static_cast<size_t>(b) * Z + j] += src[j];
      for (int j = 0; j < E; ++j) de[static_cast<size_t>(b) * E + j] += src[Z + j];
    }
  }
  std::vector<T> de1(static_cast<size_t>(B) * E, T(0)), de1p(de1.size(), T(0));
  linear_backward<T>(de1.data(), G(gb, pe2_.w), G(gb, pe2_.b), de.data(), c.e1.data(), P(pe2_.w), B,
                     E, E);
  relu_backward<T>(de1p.data(), de1.data(), c.e1p.data(), de1p.size());
  linear_backward<T>(static_cast<T*>(nullptr), G(gb, pe1_.w), G(gb, pe1_.b), de1p.data(),
                     c.w.data(), P(pe1_.w), B, K, E);
}

// ---------------------------------------------------------------------------------------
// Backward

// The backward mirrors the forward's steps in reverse: the head and the final LN (here),
// run_blocks_backward, select_and_assemble_backward, embed_backward.
template <typename T>
void PolicyT<T>::backward_serial(const Activations<T>& a, const OutputGrad<T>& g,
                                 bool straight_through, T* gb) const {
  const int B = a.B, D = cfg_.d_model, H = cfg_.chunk;
  const int n = a.rows();
  // head -> dz (B*H, d)
  std::vector<T> dz(static_cast<size_t>(B) * H * D, T(0));
  if (!g.d_z.empty()) dz = g.d_z;
  head_backward_impl(a.head, g.d_mu.empty() ? nullptr : g.d_mu.data(),
                     g.d_mean.empty() ? nullptr : g.d_mean.data(), dz.data(), gb);
  std::vector<T> dzq(dz.size(), T(0));
  layernorm_backward<T>(dzq.data(), G(gb, lnf_.g), G(gb, lnf_.b), dz.data(), a.zq.data(),
                        a.lnf_mean.data(), a.lnf_rstd.data(), P(lnf_.g), B * H, D);
  const size_t nd = static_cast<size_t>(n) * D;
  // large buffers live in the (mutable) workspace: no page faults from fresh allocations
  auto& W = a.work;
  // dx: dL/d(output of the block being differentiated); the trimmed last block's output is
  // the B*H query rows, which is exactly dzq.
  std::vector<T>& dx = W.dx;
  if (cfg_.num_layers > 0) {
    dx = dzq;
  } else {
    dx.assign(nd, T(0));
    for (int b = 0; b < B; ++b)
      std::memcpy(dx.data() + static_cast<size_t>(a.seq_off[b + 1] - H) * D,
                  dzq.data() + static_cast<size_t>(b) * H * D, sizeof(T) * H * D);
  }
  run_blocks_backward(a, dx, gb);
  std::vector<T>& dvis = W.dvis;
  std::vector<T> dinstr;
  select_and_assemble_backward(a, dx, straight_through, dvis, dinstr, gb);
  embed_backward(a, dvis, dinstr, gb);
}

// run_blocks(a, a.x0, 0, num_layers) backward, last block first: dx holds dL/d(the last
// block's output) on entry and dL/d(x0) on return.
template <typename T>
void PolicyT<T>::run_blocks_backward(const Activations<T>& a, std::vector<T>& dx, T* gb) const {
  const int B = a.B, D = cfg_.d_model, H = cfg_.chunk;
  const int NH = cfg_.num_heads, F = cfg_.mlp_ratio * D;
  const int n = a.rows();
  const size_t nd = static_cast<size_t>(n) * D;
  auto& W = a.work;
  std::vector<T>&dx1 = W.dx1, &dln = W.dln, &dfcg = W.dfcg, &dfc = W.dfc, &datty = W.datty,
  &dqkv = W.dqkv;
  int tmax = 0;
  for (int b = 0; b < B; ++b) tmax = std::max(tmax, a.seq_off[b + 1] - a.seq_off[b]);
  for (int l = cfg_.num_layers - 1; l >= 0; --l) {
    const Block& bk = blocks_[l];
    const LayerActs<T>& la = a.layers[l];
    const T* xin = l == 0 ? a.x0.data() : a.layers[l - 1].x2.data();
    const int nq = la.trimmed ? B * H : n;
    const size_t qd = static_cast<size_t>(nq) * D;
    dln.resize(std::max(nd, qd));
    dfcg.resize(static_cast<size_t>(nq) * F);
    dfc.resize(dfcg.size());
    datty.resize(qd);
    dqkv.assign(3 * nd, T(0));
    // x2 = x1 + fc2(gelu(fc(ln2(x1))))                  (nq rows)
    dx1 = dx;
    linear_backward<T>(dfcg.data(), G(gb, bk.fc2.w), G(gb, bk.fc2.b), dx.data(), la.fch_gelu.data(),
                       P(bk.fc2.w), nq, F, D, /*overwrite_dx=*/true);
    gelu_backward<T>(dfc.data(), dfcg.data(), la.fch.data(), dfc.size(), /*overwrite=*/true);
    linear_backward<T>(dln.data(), G(gb, bk.fc.w), G(gb, bk.fc.b), dfc.data(), la.ln2.data(),
                       P(bk.fc.w), nq, D, F, /*overwrite_dx=*/true);
    layernorm_backward<T>(dx1.data(), G(gb, bk.ln2.g), G(gb, bk.ln2.b), dln.data(), la.x1.data(),
                          la.ln2_mean.data(), la.ln2_rstd.data(), P(bk.ln2.g), nq, D);
    // x1 = x[rows] + proj(attn(qkv(ln1(x))))            (attention: nq query rows, n keys)
    linear_backward<T>(datty.data(), G(gb, bk.proj.w), G(gb, bk.proj.b), dx1.data(), la.atty.data(),
                       P(bk.proj.w), nq, D, D, /*overwrite_dx=*/true);
    std::vector<T>& scratch = a.scratch;
    scratch.resize(static_cast<size_t>(tmax) * tmax);
    for (int b = 0; b < B; ++b) {
      int t = a.seq_off[b + 1] - a.seq_off[b];
      int tq = la.trimmed ? H : t;
      size_t r0 = a.seq_off[b];
      size_t yrow = la.trimmed ? static_cast<size_t>(b) * H : r0;
      for (int h = 0; h < NH; ++h)
        attention_head_backward<T>(dqkv.data() + r0 * 3 * D, datty.data() + yrow * D,
                                   la.qkv.data() + r0 * 3 * D,
                                   la.att.data() + la.att_off[b] + static_cast<size_t>(h) * tq * t,
                                   t, D, NH, h, scratch.data(), tq);
    }
    linear_backward<T>(dln.data(), G(gb, bk.qkv.w), G(gb, bk.qkv.b), dqkv.data(), la.ln1.data(),
                       P(bk.qkv.w), n, D, 3 * D, /*overwrite_dx=*/true);
    // dL/d(block input): the residual path, then LN1
    if (la.trimmed) {
      dx.assign(nd, T(0));
      for (int b = 0; b < B; ++b)
        std::memcpy(dx.data() + static_cast<size_t>(a.seq_off[b + 1] - H) * D,
                    dx1.data() + static_cast<size_t>(b) * H * D, sizeof(T) * H * D);
    } else {
      dx = dx1;
    }
    layernorm_backward<T>(dx.data(), G(gb, bk.ln1.g), G(gb, bk.ln1.b), dln.data(), xin,
                          la.ln1_mean.data(), la.ln1_rstd.data(), P(bk.ln1.g), n, D);
  }
}

// select_and_assemble backward: dx (dL/d(x0)) scattered into the token sources — BOS, the
// kept visual tokens (dvis, and dL/d(mask) for the straight-through top-k), the instruction
// (dinstr), the state and the action queries — then the state projection, and with
// straight_through the top-k and the scorer. dvis and dinstr are sized here.
template <typename T>
void PolicyT<T>::select_and_assemble_backward(const Activations<T>& a, const std::vector<T>& dx,
                                              bool straight_through, std::vector<T>& dvis,
                                              std::vector<T>& dinstr, T* gb) const {
  const int B = a.B, N = cfg_.num_visual(), D = cfg_.d_model, H = cfg_.chunk, Pd = cfg_.prune_dim;
  dvis.assign(static_cast<size_t>(B) * N * D, T(0));
  dinstr.assign(a.instr.size(), T(0));
  std::vector<T> dst(static_cast<size_t>(B) * D, T(0));
  std::vector<T> dm(static_cast<size_t>(B) * N, T(0));
  for (int b = 0; b < B; ++b) {
    int r = a.seq_off[b];
    auto drow = [&](int rr) { return dx.data() + static_cast<size_t>(rr) * D; };
    for (int j = 0; j < D; ++j) G(gb, bos_)[j] += drow(r)[j];
    ++r;
    for (int nn : a.kept[b]) {
      const T* d = drow(r++);
      T* dv = dvis.data() + (static_cast<size_t>(b) * N + nn) * D;
      const T* v = a.vis.data() + (static_cast<size_t>(b) * N + nn) * D;
      T s = 0;
      for (int j = 0; j < D; ++j) {
        dv[j] += d[j];  // x = m v with m = 1
        s += d[j] * v[j];
      }
      dm[static_cast<size_t>(b) * N + nn] = s;  // dL/dm
    }
    for (int i = a.instr_off[b]; i < a.instr_off[b + 1]; ++i) {
      const T* d = drow(r++);
      for (int j = 0; j < D; ++j) dinstr[static_cast<size_t>(i) * D + j] += d[j];
    }
    std::memcpy(dst.data() + static_cast<size_t>(b) * D, drow(r++), sizeof(T) * D);
    for (int j = 0; j < H * D; ++j) G(gb, query_)[j] += drow(r)[j];
  }
  linear_backward<T>(static_cast<T*>(nullptr), G(gb, state_.w), G(gb, state_.b), dst.data(),
                     a.state.data(), P(state_.w), B, cfg_.state_dim, D);

  // straight-through top-k and the scorer, per sample; scorer weight grads per thread
  const T tau = static_cast<T>(cfg_.prune_tau);
  if (straight_through) {
    std::vector<T> ds(N);
    for (int b = 0; b < B; ++b) {
      std::fill(ds.begin(), ds.end(), T(0));
      ste_backward<T>(ds.data(), dm.data() + static_cast<size_t>(b) * N,
                      a.soft.data() + static_cast<size_t>(b) * N, N, a.kcount[b], tau);
      int L = a.instr_off[b + 1] - a.instr_off[b];
      scorer_backward<T>(dinstr.data() + static_cast<size_t>(a.instr_off[b]) * D,
                         dvis.data() + static_cast<size_t>(b) * N * D, G(gb, wq_), G(gb, wk_),
                         G(gb, wg_), G(gb, bg_), ds.data(), a.scorer[b],
                         a.instr.data() + static_cast<size_t>(a.instr_off[b]) * D,
                         a.vis.data() + static_cast<size_t>(b) * N * D, P(wq_), P(wk_), P(wg_), L,
                         N, D, Pd);
    }
  }
}

// embed backward: the instruction rows' gradient (dinstr) into the token and position
// embeddings, the visual tokens' (dvis) into the patch position and view embeddings and the
// patch projection.
template <typename T>
void PolicyT<T>::embed_backward(const Activations<T>& a, const std::vector<T>& dvis,
                                const std::vector<T>& dinstr, T* gb) const {
  const int B = a.B, N = cfg_.num_visual(), D = cfg_.d_model;
  for (int i = 0; i < static_cast<int>(a.tok.size()); ++i) {
    T* gt = G(gb, tok_) + static_cast<size_t>(a.tok[i]) * D;
    int b = static_cast<int>(std::upper_bound(a.instr_off.begin(), a.instr_off.end(), i) -
                             a.instr_off.begin()) -
            1;
    T* gp = G(gb, ipos_) + static_cast<size_t>(i - a.instr_off[b]) * D;
    const T* d = dinstr.data() + static_cast<size_t>(i) * D;
    for (int j = 0; j < D; ++j) {
      gt[j] += d[j];
      gp[j] += d[j];
    }
  }
  const int Np = cfg_.patches_per_view();
  for (int bn = 0; bn < B * N; ++bn) {
    int nn = bn % N;
    const T* d = dvis.data() + static_cast<size_t>(bn) * D;
    T* gp = G(gb, pos_) + static_cast<size_t>(nn % Np) * D;
    T* gv = G(gb, view_) + static_cast<size_t>(nn / Np) * D;
    for (int j = 0; j < D; ++j) {
      gp[j] += d[j];
      gv[j] += d[j];
    }
  }
  linear_backward<T>(static_cast<T*>(nullptr), G(gb, patch_.w), G(gb, patch_.b), dvis.data(),
                     a.patches.data(), P(patch_.w), B * N, cfg_.patch_dim(), D);
}

template class PolicyT<float>;
template class PolicyT<double>;

}  // namespace sieve::policy
