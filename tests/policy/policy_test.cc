// Whole-model tests: finite differences in double precision through every parameter, the
// pruning contract (budget, replay, per-sample batching), FiLM identity at init, FastV,
// input validation, and the tokenizer.
#include "policy/policy.h"

#include <gtest/gtest.h>

#include "fd.h"
#include "policy/tokenizer.h"

namespace sieve::policy {
namespace {

PolicyConfig tiny_config(HeadKind head = HeadKind::kFilm) {
  PolicyConfig c;
  c.image_size = 16;
  c.patch_size = 8;  // 4 patches per view, N = 8
  c.d_model = 8;
  c.num_layers = 2;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.vocab_size = 10;
  c.max_instr_len = 5;
  c.chunk = 2;
  c.prune_dim = 4;
  c.prune_tau = 0.5;
  c.head = head;
  c.pref_embed = 6;
  c.head_hidden1 = 10;
  c.head_hidden2 = 8;
  return c;
}

PolicyBatch make_batch(const PolicyConfig& c, int B, uint64_t seed) {
  Rng rng(seed);
  PolicyBatch b;
  b.batch = B;
  b.images_u8.resize(static_cast<size_t>(B) * c.num_views * c.image_size * c.image_size * 3);
  for (auto& p : b.images_u8) p = static_cast<uint8_t>(rng.next_u64() & 255);
  for (int i = 0; i < B; ++i) {
    std::vector<int32_t> t;
    int L = 1 + static_cast<int>(rng.next_u64() % 4);
    for (int l = 0; l < L; ++l) t.push_back(static_cast<int32_t>(rng.next_u64() % c.vocab_size));
    b.tokens.push_back(t);
  }
  for (int i = 0; i < B * c.state_dim; ++i) b.state.push_back(static_cast<float>(rng.normal()));
  for (int i = 0; i < B; ++i) {
    float w0 = static_cast<float>(rng.uniform());
    b.pref.push_back(w0);
    b.pref.push_back(1 - w0);
  }
  b.prune = {PruneConfig{}};
  return b;
}

// Randomise every parameter (including the zero-initialised FiLM generators) so that no
// gradient is trivially zero.
template <typename T>
void randomise(PolicyT<T>& p, uint64_t seed, double scale = 0.5) {
  Rng rng(seed);
  for (size_t i = 0; i < p.params().size(); ++i)
    p.params().data()[i] += static_cast<T>(scale * rng.normal());
}

// Copies each of stage I's parameters into the one of the same name in a policy with a
// residual branch, whose branch keeps its own (zero-initialised output) weights.
template <typename T>
void copy_stage1(const PolicyT<T>& stage1, PolicyT<T>& to) {
  for (const auto& s : stage1.params().slices()) {
    const ParamSlice* d = to.params().find(s.name);
    ASSERT_NE(d, nullptr) << s.name;
    std::copy_n(stage1.params().data() + s.offset, s.size, to.params().data() + d->offset);
  }
}

struct Probe {
  std::vector<double> r_mean, r_mu, r_ls, r_z, r_goal;
  double loss(const PolicyOutput<double>& o) const {
    return test::dot(o.mean, r_mean) + test::dot(o.mu, r_mu) + test::dot(o.log_std, r_ls) +
           test::dot(o.z, r_z) + (r_goal.empty() ? 0.0 : test::dot(o.goal, r_goal));
  }
};

void check_model_fd(HeadKind head, std::vector<PruneConfig> prune, int residual = 0, bool gain = false,
                    bool goal = false, bool raw_w = false) {
  PolicyConfig c = tiny_config(head);
  c.residual_hidden = residual;
  c.residual_gain = gain;
  c.residual_raw_w = raw_w;
  c.goal_head = goal;
  PolicyT<double> pol(c, 3);
  randomise(pol, 4);
  PolicyBatch batch = make_batch(c, 3, 5);
  batch.prune = prune;
  Activations<double> act;
  auto out = pol.forward(batch, act);
  Rng rng(6);
  Probe pr{test::randn(out.mean.size(), rng), test::randn(out.mu.size(), rng),
           test::randn(out.log_std.size(), rng), test::randn(out.z.size(), rng), test::randn(out.goal.size(), rng)};
  EXPECT_EQ(out.goal.size(), goal ? 3u * 3 : 0u);
  OutputGrad<double> g{pr.r_mean, pr.r_mu, pr.r_ls, pr.r_z, pr.r_goal};
  pol.zero_grad();
  pol.backward(act, g, /*straight_through=*/false);
  auto kept0 = out.kept;
  auto f = [&] {
    Activations<double> a2;
    auto o = pol.forward(batch, a2);
    EXPECT_EQ(o.kept, kept0) << "selection changed under a finite-difference step";
    return pr.loss(o);
  };
  auto& P = pol.params();
  for (const auto& s : P.slices()) {
    bool scorer = s.name.rfind("prune.", 0) == 0;
    std::vector<double> x(P.data() + s.offset, P.data() + s.offset + s.size);
    std::vector<double> ga(P.grad() + s.offset, P.grad() + s.offset + s.size);
    if (scorer) {  // without the straight-through estimator the scorer gets no gradient
      for (double v : ga) EXPECT_EQ(v, 0.0) << s.name;
      continue;
    }
    // unused rows of embeddings (tokens not in the batch) have zero gradient; skip them
    if (s.name == "instr.tok" || s.name == "instr.pos") continue;
    auto fx = [&] {
      std::copy(x.begin(), x.end(), P.data() + s.offset);
      return f();
    };
    // atol 1e-7: roundoff of a central difference of an O(10) loss at h = 1e-6
    test::expect_grad_close(x, ga, fx, s.name.c_str(), 1e-6, 1e-5, 1e-7, 24);
    std::copy(x.begin(), x.end(), P.data() + s.offset);
  }
  // embeddings of the tokens that occur: check the rows in use
  for (const char* name : {"instr.tok", "instr.pos"}) {
    const ParamSlice* s = P.find(name);
    ASSERT_NE(s, nullptr);
    std::vector<double> x(P.data() + s->offset, P.data() + s->offset + s->size);
    std::vector<double> ga(P.grad() + s->offset, P.grad() + s->offset + s->size);
    auto fx = [&] {
      std::copy(x.begin(), x.end(), P.data() + s->offset);
      return f();
    };
    test::expect_grad_close(x, ga, fx, name, 1e-6, 1e-5, 1e-7);
    std::copy(x.begin(), x.end(), P.data() + s->offset);
  }
  // with the straight-through estimator the scorer does learn
  pol.zero_grad();
  pol.backward(act, g, /*straight_through=*/true);
  double gsum = 0;
  for (const char* name : {"prune.wq", "prune.wk", "prune.gate.w"}) {
    const ParamSlice* s = P.find(name);
    for (size_t i = 0; i < s->size; ++i) gsum += std::abs(P.grad()[s->offset + i]);
  }
  EXPECT_GT(gsum, 1e-8);
}

PruneConfig pc(double keep, bool noise = false, uint64_t seed = 0, int k = -1) {
  PruneConfig p;
  p.keep_ratio = keep;
  p.k = k;
  p.noise = noise;
  p.sigma = noise ? 0.3 : 0.0;
  p.seed = seed;
  return p;
}

TEST(PolicyGrad, FilmModelMatchesFiniteDifferencesAtFullKeep) {
  check_model_fd(HeadKind::kFilm, {pc(1.0)});
}
TEST(PolicyGrad, FilmModelMatchesFiniteDifferencesWhenPruningWithNoise) {
  check_model_fd(HeadKind::kFilm, {pc(0.5, true, 11), pc(0.3, true, 12), pc(1.0, false, 0, 3)});
}
TEST(PolicyGrad, ConcatModelMatchesFiniteDifferencesWhenPruning) {
  check_model_fd(HeadKind::kConcat, {pc(0.5, true, 13)});
}

TEST(PolicyGrad, ResidualHeadMatchesFiniteDifferencesWhenPruning) {
  check_model_fd(HeadKind::kFilm, {pc(0.5, true, 14)}, 5);
}
// The goal head (BC's aux_goal): its weights and what it sends back into z and the backbone.
TEST(PolicyGrad, GoalHeadMatchesFiniteDifferencesWhenPruning) {
  check_model_fd(HeadKind::kFilm, {pc(0.5, true, 15)}, 0, false, true);
}

TEST(PolicyGrad, ResidualGainMatchesFiniteDifferences) {
  check_model_fd(HeadKind::kFilm, {pc(1.0)}, 4, true);
}
TEST(PolicyGrad, ResidualGainReadingTheRawPreferenceMatchesFiniteDifferences) {
  check_model_fd(HeadKind::kFilm, {pc(1.0)}, 4, true, false, true);
  check_model_fd(HeadKind::kFilm, {pc(0.5, true, 16)}, 5, false, false, true);  // [z, e, w]
}

TEST(PolicyPrune, BudgetAndReplay) {
  PolicyConfig c = tiny_config();
  Policy pol(c, 1);
  randomise(pol, 2);
  PolicyBatch b = make_batch(c, 2, 3);
  Activations<float> act;
  const int N = c.num_visual();
  EXPECT_EQ(pc(0.45).resolve_k(128), 57);  // floor(rho N) as PARL-VLA
  EXPECT_EQ(pc(0.5).resolve_k(128), 64);
  EXPECT_EQ(pc(0.01).resolve_k(128), 1);
  EXPECT_EQ(pc(1.0, false, 0, 500).resolve_k(128), 128);
  EXPECT_THROW(pc(0.0).resolve_k(128), std::invalid_argument);
  EXPECT_THROW(pc(1.5).resolve_k(128), std::invalid_argument);

  b.prune = {pc(0.5, true, 77)};
  auto o1 = pol.forward(b, act);
  auto o2 = pol.forward(b, act);
  ASSERT_EQ(o1.kept.size(), 2u);
  for (auto& k : o1.kept) {
    EXPECT_EQ(static_cast<int>(k.size()), N / 2);
    EXPECT_TRUE(std::is_sorted(k.begin(), k.end()));
  }
  EXPECT_EQ(o1.kept, o2.kept);  // same config replays the same set ...
  EXPECT_EQ(o1.mean, o2.mean);  // ... and the same actions, bit for bit
  // Without noise the kept set is the top-k of the returned scores.
  b.prune = {pc(0.5)};
  auto o3 = pol.forward(b, act);
  for (int s = 0; s < 2; ++s) {
    auto expect = topk_indices(o3.scores[s].data(), N, N / 2);
    EXPECT_EQ(o3.kept[s], expect);
  }
  // Large noise with different seeds changes the selection for at least one seed.
  bool changed = false;
  for (uint64_t seed = 1; seed < 20 && !changed; ++seed) {
    PruneConfig p = pc(0.5, true, seed);
    p.sigma = 10.0;
    b.prune = {p};
    changed = pol.forward(b, act).kept != o3.kept;
  }
  EXPECT_TRUE(changed);
  // noise off: the seed is irrelevant
  b.prune = {pc(0.5, false, 999)};
  EXPECT_EQ(pol.forward(b, act).kept, o3.kept);
}

TEST(PolicyPrune, BatchOfMixedBudgetsEqualsSamplesAlone) {
  PolicyConfig c = tiny_config();
  PolicyT<double> pol(c, 1);
  randomise(pol, 2);
  PolicyBatch b = make_batch(c, 3, 4);
  b.prune = {pc(1.0), pc(0.5, true, 5), pc(0.25, true, 6)};
  Activations<double> act;
  auto all = pol.forward(b, act);
  OutputGrad<double> g;
  Rng rng(9);
  g.d_mean = test::randn(all.mean.size(), rng);
  pol.zero_grad();
  pol.backward(act, g);
  std::vector<double> grad_all(pol.params().grad(), pol.params().grad() + pol.params().size());
  std::vector<double> grad_sum(pol.params().size(), 0.0);
  const int A = c.act_dim();
  for (int s = 0; s < 3; ++s) {
    PolicyBatch one;
    one.batch = 1;
    size_t img = b.images_u8.size() / 3;
    one.images_u8.assign(b.images_u8.begin() + s * img, b.images_u8.begin() + (s + 1) * img);
    one.tokens = {b.tokens[s]};
    one.state.assign(b.state.begin() + s * c.state_dim, b.state.begin() + (s + 1) * c.state_dim);
    one.pref.assign(b.pref.begin() + s * c.pref_dim, b.pref.begin() + (s + 1) * c.pref_dim);
    one.prune = {b.prune[s]};
    Activations<double> a1;
    auto o = pol.forward(one, a1);
    EXPECT_EQ(o.kept[0], all.kept[s]);
    for (int j = 0; j < A; ++j) EXPECT_NEAR(o.mean[j], all.mean[s * A + j], 1e-12);
    OutputGrad<double> g1;
    g1.d_mean.assign(g.d_mean.begin() + s * A, g.d_mean.begin() + (s + 1) * A);
    pol.zero_grad();
    pol.backward(a1, g1);
    for (size_t i = 0; i < grad_sum.size(); ++i) grad_sum[i] += pol.params().grad()[i];
  }
  for (size_t i = 0; i < grad_sum.size(); ++i)
    ASSERT_NEAR(grad_all[i], grad_sum[i], 1e-10 * (1 + std::abs(grad_sum[i]))) << i;
}

TEST(PolicyHead, FilmStartsAsTheIdentitySoThePreferenceHasNoEffect) {
  PolicyConfig c = tiny_config(HeadKind::kFilm);
  Policy pol(c, 1);
  PolicyBatch b = make_batch(c, 2, 3);
  Activations<float> act;
  b.pref = {1, 0, 1, 0};
  auto o1 = pol.forward(b, act);
  b.pref = {0, 1, 0.3f, 0.7f};
  auto o2 = pol.forward(b, act);
  EXPECT_EQ(o1.mu, o2.mu);  // exactly: gamma = 1 + 0, beta = 0
  for (const char* n : {"head.film0.w", "head.film0.b", "head.film1.w", "head.film1.b"}) {
    const ParamSlice* s = pol.params().find(n);
    ASSERT_NE(s, nullptr) << n;
    for (size_t i = 0; i < s->size; ++i) EXPECT_EQ(pol.params().data()[s->offset + i], 0.0f);
  }
  // Once the generator moves, the preference steers the action.
  randomise(pol, 8, 0.1);
  auto o3 = pol.forward(b, act);
  b.pref = {1, 0, 1, 0};
  auto o4 = pol.forward(b, act);
  EXPECT_NE(o3.mu, o4.mu);
  // The concatenation variant has no FiLM generator.
  Policy cat(tiny_config(HeadKind::kConcat), 1);
  EXPECT_EQ(cat.params().find("head.film0.w"), nullptr);
}

// Stage II's residual branch starts at zero output: a residual policy holding a stage-I
// policy's weights acts exactly as it does, and once the branch moves it shifts mu by at most
// residual_scale. Its config survives a checkpoint.
TEST(PolicyHead, ResidualBranchStartsAsTheStageIHeadAndStaysBounded) {
  PolicyConfig c = tiny_config(HeadKind::kFilm);
  Policy base(c, 1);
  randomise(base, 9, 0.1);
  PolicyConfig rc = c;
  rc.residual_hidden = 7;
  rc.residual_scale = 0.25;
  Policy res(rc, 2);
  copy_stage1(base, res);
  ASSERT_NE(res.params().find("head.res0.w"), nullptr);
  EXPECT_EQ(base.params().find("head.res0.w"), nullptr);
  PolicyBatch b = make_batch(c, 3, 4);
  Activations<float> a1, a2;
  auto o1 = base.forward(b, a1);
  auto o2 = res.forward(b, a2);
  EXPECT_EQ(o1.mu, o2.mu);  // exactly: tanh(0) = 0
  EXPECT_EQ(o1.mean, o2.mean);
  const ParamSlice* w1 = res.params().find("head.res1.w");
  for (size_t i = 0; i < w1->size; ++i) res.params().data()[w1->offset + i] = 50.0f * ((i % 3) - 1.0f);
  auto o3 = res.forward(b, a2);
  double moved = 0;
  for (size_t i = 0; i < o3.mu.size(); ++i) {
    EXPECT_LE(std::fabs(o3.mu[i] - o1.mu[i]), 0.25 + 1e-6);
    moved = std::max(moved, static_cast<double>(std::fabs(o3.mu[i] - o1.mu[i])));
  }
  EXPECT_GT(moved, 0.1);
  PolicyConfig bad = rc;
  bad.residual_scale = 0;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

// A preference encoder that maps every w to the same e (as a preference-blind stage I nearly
// does) leaves a gain on e alone the same for every preference; the gain that also reads the
// raw w differs between them, and it too starts as the stage-I head exactly.
TEST(PolicyHead, GainReadingTheRawPreferenceTellsPreferencesApartWhereEDoesNot) {
  auto gains = [](bool raw_w) -> double {
    PolicyConfig c = tiny_config(HeadKind::kFilm);
    c.residual_hidden = 6;
    c.residual_gain = true;
    c.residual_raw_w = raw_w;
    PolicyT<double> pol(c, 3);
    randomise(pol, 5, 0.3);
    const ParamSlice* pw = pol.params().find("head.pref.fc1.w");  // e no longer depends on w
    if (!pw) return ADD_FAILURE() << "no head.pref.fc1.w", -1.0;
    std::fill_n(pol.params().data() + pw->offset, pw->size, 0.0);
    std::vector<double> z(static_cast<size_t>(2) * c.z_dim(), 0.4), w = {1.0, 0.0, 0.0, 1.0};
    HeadCache<double> hc;
    pol.head_forward(z.data(), w.data(), 2, hc);
    double diff = 0;
    for (int i = 0; i < c.act_dim(); ++i) diff = std::max(diff, std::fabs(hc.ro[i] - hc.ro[c.act_dim() + i]));
    EXPECT_EQ(hc.rin.size(), static_cast<size_t>(2) * c.residual_in());
    return diff;
  };
  EXPECT_EQ(gains(false), 0.0);
  EXPECT_GT(gains(true), 1e-3);
  PolicyConfig c = tiny_config(HeadKind::kFilm);
  c.residual_hidden = 6;
  c.residual_gain = true;
  PolicyConfig cw = c;
  cw.residual_raw_w = true;
  EXPECT_FALSE(c == cw);
  EXPECT_EQ(cw.residual_in(), c.residual_in() + c.pref_dim);
  PolicyT<double> base(tiny_config(HeadKind::kFilm), 1), res(cw, 1);
  randomise(base, 9, 0.1);
  copy_stage1(base, res);
  PolicyBatch b = make_batch(base.config(), 3, 4);
  Activations<double> a1, a2;
  EXPECT_EQ(base.forward(b, a1).mu, res.forward(b, a2).mu);  // res1 starts at zero: a gain of 1
}

// The task offset is a separate map of the instruction's bag: res0 keeps its width, the model
// config tells it apart, and zero at start it leaves the full forward as the stage-I head's.
TEST(PolicyHead, TaskOffsetStartsAtTheStageIHeadAndKeepsTheBranchInput) {
  PolicyConfig c = tiny_config(HeadKind::kFilm);
  c.residual_hidden = 6;
  c.residual_gain = c.residual_raw_w = true;
  PolicyConfig co = c;
  co.residual_task_offset = true;
  EXPECT_FALSE(c == co);
  EXPECT_EQ(co.residual_in(), c.residual_in());
  EXPECT_FALSE(c.reads_task());
  EXPECT_TRUE(co.reads_task());
  PolicyT<double> base(tiny_config(HeadKind::kFilm), 1), res(co, 1);
  ASSERT_NE(res.params().find("head.res_task.w"), nullptr);
  randomise(base, 9, 0.1);
  copy_stage1(base, res);
  PolicyBatch b = make_batch(base.config(), 3, 4);
  Activations<double> a1, a2;
  EXPECT_EQ(base.forward(b, a1).mu, res.forward(b, a2).mu);
  PolicyConfig cs = co;  // the per-task slope too: another map, zero at start as well
  cs.residual_task_slope = true;
  EXPECT_FALSE(cs == co);
  PolicyT<double> sl(cs, 1);
  ASSERT_NE(sl.params().find("head.res_slope.w"), nullptr);
  copy_stage1(base, sl);
  Activations<double> a3;
  EXPECT_EQ(base.forward(b, a1).mu, sl.forward(b, a3).mu);
}

// A full forward of a batch of B samples and the head-only forward on its features.
struct HeadRun {
  Activations<double> act;
  PolicyOutput<double> o;
  HeadCache<double> hc;
};
HeadRun head_run(const PolicyT<double>& pol, int B, uint64_t seed) {
  HeadRun r;
  PolicyBatch b = make_batch(pol.config(), B, seed);
  r.o = pol.forward(b, r.act);
  std::vector<double> w(b.pref.begin(), b.pref.end());
  pol.head_forward(r.o.z.data(), w.data(), B, r.hc);
  return r;
}

TEST(PolicyHead, HeadOnlyPathMatchesFullForwardAndBackward) {
  PolicyConfig c = tiny_config();
  PolicyT<double> pol(c, 1);
  randomise(pol, 2);
  auto [act, o, hc] = head_run(pol, 2, 3);
  // equal up to roundoff: the full forward may split the batch across threads
  for (size_t i = 0; i < o.mean.size(); ++i) EXPECT_NEAR(hc.mean[i], o.mean[i], 1e-14);
  // head-only gradient = the head part of the full gradient
  Rng rng(4);
  OutputGrad<double> g;
  g.d_mean = test::randn(o.mean.size(), rng);
  pol.zero_grad();
  pol.backward(act, g);
  std::vector<double> full(pol.params().grad(), pol.params().grad() + pol.params().size());
  pol.zero_grad();
  pol.head_backward(hc, nullptr, g.d_mean.data(), nullptr);
  for (const auto& s : pol.params().slices()) {
    bool head = s.name.rfind(Policy::kHeadPrefix, 0) == 0 && s.name != "head.log_std";
    for (size_t i = 0; i < s.size; ++i) {
      double hv = pol.params().grad()[s.offset + i];
      if (head)
        ASSERT_NEAR(hv, full[s.offset + i], 1e-12) << s.name;
      else
        ASSERT_EQ(hv, 0.0) << s.name;
    }
  }
}

// A gradient with respect to the residual branch's pre-tanh output (d_res_pre) reaches the
// parameters as the same gradient sent through mu would: for the additive residual,
// mu = mu_head + s tanh(pre), so d_mu = G / (s (1 - tanh^2)) and d_res_pre = G must agree.
TEST(PolicyHead, ResidualPreTanhGradientEqualsTheSameGradientThroughMu) {
  PolicyConfig c = tiny_config();
  c.residual_hidden = 5;
  c.residual_scale = 0.4;
  PolicyT<double> pol(c, 1);
  randomise(pol, 2);  // the branch's last layer away from zero
  const HeadRun run = head_run(pol, 3, 5);
  const HeadCache<double>& hc = run.hc;
  Rng rng(6);
  auto G = test::randn(hc.mu.size(), rng);
  std::vector<double> dmu(G.size());
  for (size_t i = 0; i < G.size(); ++i) dmu[i] = G[i] / (c.residual_scale * (1 - hc.ro[i] * hc.ro[i]));
  pol.zero_grad();
  pol.head_backward(hc, dmu.data(), nullptr, nullptr);
  std::vector<double> via_mu(pol.params().grad(), pol.params().grad() + pol.params().size());
  pol.zero_grad();
  pol.head_backward(hc, nullptr, nullptr, nullptr, G.data());
  int branch = 0;
  for (const auto& s : pol.params().slices()) {
    if (s.name.rfind(Policy::kResidualPrefix, 0) != 0) continue;
    ++branch;
    for (size_t i = 0; i < s.size; ++i) ASSERT_NEAR(pol.params().grad()[s.offset + i], via_mu[s.offset + i], 1e-9) << s.name;
  }
  EXPECT_EQ(branch, 4);  // res0.w, res0.b, res1.w, res1.b
  PolicyT<double> plain(tiny_config(), 1);
  EXPECT_THROW(plain.head_backward(head_run(plain, 3, 5).hc, nullptr, nullptr, nullptr, G.data()), std::invalid_argument);
}

TEST(PolicyFastV, FullKeepEqualsLearnedFullKeepAndPrunesByAttention) {
  PolicyConfig c = tiny_config();
  c.num_layers = 3;
  c.fastv_layer = 2;
  PolicyT<double> pol(c, 1);
  randomise(pol, 2, 0.2);
  PolicyBatch b = make_batch(c, 2, 3);
  Activations<double> act;
  b.prune = {pc(1.0)};
  auto learned = pol.forward(b, act);
  PruneConfig f = pc(1.0);
  f.ranking = Ranking::kFastV;
  b.prune = {f};
  auto fast = pol.forward(b, act);
  for (size_t i = 0; i < learned.mean.size(); ++i)
    EXPECT_NEAR(fast.mean[i], learned.mean[i], 1e-12);
  // attention mass onto visual tokens: non-negative, at most 1
  for (auto& s : fast.scores) {
    double sum = 0;
    for (double v : s) {
      EXPECT_GE(v, 0.0);
      sum += v;
    }
    EXPECT_LE(sum, 1.0 + 1e-12);
  }
  f.keep_ratio = 0.5;
  b.prune = {f};
  auto pruned = pol.forward(b, act);
  for (int s = 0; s < 2; ++s)
    EXPECT_EQ(pruned.kept[s], topk_indices(fast.scores[s].data(), c.num_visual(), 4));
  EXPECT_NE(pruned.mean, fast.mean);
  OutputGrad<double> g;
  EXPECT_THROW(pol.backward(act, g), std::logic_error);
}

TEST(PolicyInput, ShapeErrorsThrowInvalidArgument) {
  PolicyConfig c = tiny_config();
  Policy pol(c, 1);
  Activations<float> act;
  PolicyBatch b = make_batch(c, 2, 3);
  EXPECT_NO_THROW(pol.forward(b, act));
  auto bad = b;
  bad.images_u8.pop_back();
  EXPECT_THROW(pol.forward(bad, act), std::invalid_argument);
  bad = b;
  bad.images_f.assign(b.images_u8.size(), 0.5f);
  EXPECT_THROW(pol.forward(bad, act), std::invalid_argument);  // both image kinds set
  bad = b;
  bad.tokens[0].push_back(c.vocab_size);
  EXPECT_THROW(pol.forward(bad, act), std::invalid_argument);
  bad = b;
  bad.state.pop_back();
  EXPECT_THROW(pol.forward(bad, act), std::invalid_argument);
  bad = b;
  bad.prune = {PruneConfig{}, PruneConfig{}, PruneConfig{}};
  EXPECT_THROW(pol.forward(bad, act), std::invalid_argument);
  PolicyConfig badc = c;
  badc.d_model = 7;
  EXPECT_THROW(Policy{badc}, std::invalid_argument);
  // float images in [0, 1] give the same result as the equivalent bytes
  auto fb = b;
  fb.images_u8.clear();
  for (auto p : b.images_u8) fb.images_f.push_back(p / 255.0f);
  auto o1 = pol.forward(b, act);
  auto o2 = pol.forward(fb, act);
  for (size_t i = 0; i < o1.mean.size(); ++i) EXPECT_NEAR(o1.mean[i], o2.mean[i], 1e-6);
  // instructions longer than max_instr_len are truncated, not rejected
  auto lb = b;
  lb.tokens[0].assign(20, 2);
  EXPECT_NO_THROW(pol.forward(lb, act));
}

TEST(Tokenizer, LowercasesSplitsAndMapsUnknownWords) {
  Tokenizer t = Tokenizer::build({"Open the drawer, carefully!", "press the button"});
  EXPECT_EQ(t.words()[0], "<pad>");
  EXPECT_EQ(t.words()[1], "<unk>");
  EXPECT_EQ(t.size(), 2 + 6);
  auto ids = t.encode("OPEN the   window");
  ASSERT_EQ(ids.size(), 3u);
  EXPECT_EQ(ids[0], t.id("open"));
  EXPECT_EQ(ids[2], Tokenizer::kUnk);
  EXPECT_EQ(t.encode("open the drawer carefully", 2).size(), 2u);
  EXPECT_EQ(Tokenizer::split("don't-stop"), (std::vector<std::string>{"don't", "stop"}));
  Tokenizer u = Tokenizer::from_words(t.words());
  EXPECT_EQ(u.encode("press the button"), t.encode("press the button"));
  EXPECT_THROW(Tokenizer::from_words({"a", "b"}), std::invalid_argument);
  EXPECT_THROW(Tokenizer::from_words({"<pad>", "<unk>", "x", "x"}), std::invalid_argument);
}

}  // namespace
}  // namespace sieve::policy
