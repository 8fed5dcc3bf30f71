// The whole model against the PyTorch reference (tests/policy/reference/policy_ref.py, which
// wrote golden.bin beside itself): same weights and inputs, pruning at keep < 1 with fixed
// noise seeds, FiLM and concatenation heads, and the FiLM head with stage II's residual branch. Outputs, kept sets, the loss, every parameter
// gradient and a 10-step AdamW + clipping trajectory must agree: in double to ~1e-9
// (only summation order differs), and the float build to float tolerances.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "common/binio.h"
#include "policy/distribution.h"
#include "policy/optim.h"
#include "policy/policy.h"

namespace sieve::policy {
namespace {

struct Tensor {
  std::vector<int64_t> shape;
  std::vector<double> v;
};
using Golden = std::map<std::string, Tensor>;

const Golden& golden() {
  static Golden g = [] {
    Golden out;
    const char magic[9] = "SIEVEGLD";
    auto r = BinaryReader::from_file(
        std::string(SIEVE_SOURCE_DIR) + "/tests/policy/reference/golden.bin", magic, 1);
    uint32_t n = r.get<uint32_t>();
    for (uint32_t i = 0; i < n; ++i) {
      std::string name = r.get_string();
      Tensor t;
      uint32_t nd = r.get<uint32_t>();
      for (uint32_t d = 0; d < nd; ++d) t.shape.push_back(r.get<int64_t>());
      t.v = r.get_vector<double>();
      out[name] = std::move(t);
    }
    return out;
  }();
  return g;
}

const Tensor& G(const std::string& name) {
  auto it = golden().find(name);
  if (it == golden().end()) throw std::runtime_error("golden.bin lacks " + name);
  return it->second;
}
double S(const std::string& name) {
  return G(name).v.at(0);
}

PolicyConfig config_of(const std::string& pre) {
  PolicyConfig c;
  auto i = [&](const char* k) { return static_cast<int>(S(pre + "cfg." + k)); };
  c.image_size = i("image_size");
  c.patch_size = i("patch_size");
  c.num_views = i("num_views");
  c.d_model = i("d_model");
  c.num_layers = i("num_layers");
  c.num_heads = i("num_heads");
  c.mlp_ratio = i("mlp_ratio");
  c.vocab_size = i("vocab_size");
  c.max_instr_len = i("max_instr_len");
  c.state_dim = i("state_dim");
  c.action_dim = i("action_dim");
  c.chunk = i("chunk");
  c.pref_dim = i("pref_dim");
  c.prune_dim = i("prune_dim");
  c.prune_tau = S(pre + "cfg.prune_tau");
  c.head = static_cast<HeadKind>(i("head"));
  c.pref_embed = i("pref_embed");
  c.head_hidden1 = i("head_hidden1");
  c.head_hidden2 = i("head_hidden2");
  c.log_std_init = S(pre + "cfg.log_std_init");
  c.fastv_layer = i("fastv_layer");
  if (golden().count(pre + "cfg.residual_hidden")) {
    c.residual_hidden = i("residual_hidden");
    c.residual_scale = S(pre + "cfg.residual_scale");
    if (golden().count(pre + "cfg.residual_gain")) c.residual_gain = S(pre + "cfg.residual_gain") != 0;
    if (golden().count(pre + "cfg.residual_raw_w")) c.residual_raw_w = S(pre + "cfg.residual_raw_w") != 0;
    if (golden().count(pre + "cfg.residual_task")) c.residual_task = S(pre + "cfg.residual_task") != 0;
    if (golden().count(pre + "cfg.residual_task_offset"))
      c.residual_task_offset = S(pre + "cfg.residual_task_offset") != 0;
    if (golden().count(pre + "cfg.residual_task_slope"))
      c.residual_task_slope = S(pre + "cfg.residual_task_slope") != 0;
    if (golden().count(pre + "cfg.residual_linear")) c.residual_linear = S(pre + "cfg.residual_linear") != 0;
  }
  return c;
}

PolicyBatch batch_of(const std::string& pre, const PolicyConfig& c) {
  PolicyBatch b;
  const auto& st = G(pre + "in.state");
  b.batch = static_cast<int>(st.shape[0]);
  for (double v : G(pre + "in.images").v) b.images_u8.push_back(static_cast<uint8_t>(v));
  for (int i = 0; i < b.batch; ++i) {
    std::vector<int32_t> t;
    for (double v : G(pre + "in.tokens." + std::to_string(i)).v)
      t.push_back(static_cast<int32_t>(v));
    b.tokens.push_back(t);
  }
  for (double v : st.v) b.state.push_back(static_cast<float>(v));
  for (double v : G(pre + "in.pref").v) b.pref.push_back(static_cast<float>(v));
  const auto& pr = G(pre + "in.prune");
  for (int i = 0; i < b.batch; ++i) {
    PruneConfig p;
    p.keep_ratio = pr.v[i * 5 + 0];
    p.k = static_cast<int>(pr.v[i * 5 + 1]);
    p.noise = pr.v[i * 5 + 2] != 0;
    p.sigma = pr.v[i * 5 + 3];
    p.seed = static_cast<uint64_t>(pr.v[i * 5 + 4]);
    b.prune.push_back(p);
  }
  (void)c;
  return b;
}

template <typename T>
void load_params(PolicyT<T>& pol, const std::string& pre, const std::string& kind = "param.") {
  auto& P = pol.params();
  size_t n_golden = 0;
  for (auto& [name, t] : golden())
    if (name.rfind(pre + kind, 0) == 0) ++n_golden;
  ASSERT_EQ(n_golden, P.slices().size()) << "parameter sets differ";
  for (const auto& s : P.slices()) {
    const Tensor& t = G(pre + kind + s.name);
    ASSERT_EQ(t.shape, s.shape) << s.name;
    for (size_t i = 0; i < s.size; ++i) P.data()[s.offset + i] = static_cast<T>(t.v[i]);
  }
}

// The reference's test loss and its gradient w.r.t. the outputs:
//   L = mean((mean - target)^2) - 0.1 mean_b log pi(u_b) + 0.01 mean(z^2).
template <typename T>
double loss_and_grad(const PolicyOutput<T>& o, const std::string& pre, OutputGrad<T>& g) {
  const auto& tg = G(pre + "in.target").v;
  const auto& u = G(pre + "in.u").v;
  const int B = o.B;
  const int A = static_cast<int>(o.log_std.size());
  const size_t nz = o.z.size();
  g.d_mean.assign(o.mean.size(), T(0));
  g.d_mu.assign(o.mu.size(), T(0));
  g.d_log_std.assign(A, T(0));
  g.d_z.assign(nz, T(0));
  double mse = 0, lp = 0, zz = 0;
  for (size_t i = 0; i < o.mean.size(); ++i) {
    double d = o.mean[i] - tg[i];
    mse += d * d;
    g.d_mean[i] = static_cast<T>(2 * d / o.mean.size());
  }
  std::vector<T> ub(A);
  for (int b = 0; b < B; ++b) {
    for (int j = 0; j < A; ++j) ub[j] = static_cast<T>(u[b * A + j]);
    lp += squashed_log_prob<T>(o.mu.data() + b * A, o.log_std.data(), ub.data(), A);
    squashed_log_prob_backward<T>(o.mu.data() + b * A, o.log_std.data(), ub.data(), A,
                                  static_cast<T>(-0.1 / B), g.d_mu.data() + b * A,
                                  g.d_log_std.data());
  }
  for (size_t i = 0; i < nz; ++i) {
    zz += static_cast<double>(o.z[i]) * o.z[i];
    g.d_z[i] = static_cast<T>(0.01 * 2 * o.z[i] / nz);
  }
  return mse / o.mean.size() - 0.1 * lp / B + 0.01 * zz / nz;
}

void expect_close(const std::vector<double>& got, const std::vector<double>& want, double rtol,
                  double atol, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  int bad = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    double tol = atol + rtol * std::abs(want[i]);
    if (!(std::abs(got[i] - want[i]) <= tol) && bad++ < 3)
      ADD_FAILURE() << what << "[" << i << "]: " << got[i] << " vs torch " << want[i];
  }
  EXPECT_EQ(bad, 0) << what;
}
template <typename T>
std::vector<double> dbl(const std::vector<T>& v) {
  return std::vector<double>(v.begin(), v.end());
}

template <typename T>
void check_case(const std::string& pre, double rtol, double atol, double traj_rtol) {
  PolicyConfig c = config_of(pre);
  PolicyT<T> pol(c, 1);
  load_params(pol, pre);
  PolicyBatch b = batch_of(pre, c);
  Activations<T> act;
  auto o = pol.forward(b, act);
  expect_close(dbl(o.mean), G(pre + "out.mean").v, rtol, atol, pre + "mean");
  expect_close(dbl(o.mu), G(pre + "out.mu").v, rtol, atol, pre + "mu");
  expect_close(dbl(o.z), G(pre + "out.z").v, rtol, atol, pre + "z");
  std::vector<double> sc;
  for (auto& s : o.scores) sc.insert(sc.end(), s.begin(), s.end());
  expect_close(sc, G(pre + "out.scores").v, rtol, atol, pre + "scores");
  for (int i = 0; i < b.batch; ++i) {
    std::vector<int> want;
    for (double v : G(pre + "out.kept." + std::to_string(i)).v) want.push_back(static_cast<int>(v));
    EXPECT_EQ(o.kept[i], want) << pre << "kept set of sample " << i;
  }
  EXPECT_LT(o.kept[1].size(), static_cast<size_t>(c.num_visual()));  // the case really prunes
  OutputGrad<T> g;
  double loss = loss_and_grad(o, pre, g);
  EXPECT_NEAR(loss, S(pre + "loss"), atol + rtol * std::abs(S(pre + "loss"))) << pre << "loss";
  pol.zero_grad();
  pol.backward(act, g);
  int compared = 0;
  for (const auto& s : pol.params().slices()) {
    std::vector<double> got(pol.params().grad() + s.offset,
                            pol.params().grad() + s.offset + s.size);
    const auto& want = G(pre + "grad." + s.name).v;
    double scale = 0;
    for (double w : want) scale = std::max(scale, std::abs(w));
    // tolerance relative to the tensor's largest gradient: tiny entries carry roundoff
    expect_close(got, want, rtol, atol + rtol * scale, pre + "grad." + s.name);
    ++compared;
  }
  EXPECT_EQ(compared, static_cast<int>(pol.params().slices().size()));
  // the scorer receives its straight-through gradient
  double gq = 0;
  for (double v : G(pre + "grad.prune.wq").v) gq += std::abs(v);
  EXPECT_GT(gq, 0.0);

  // 10-step AdamW trajectory with gradient clipping
  PolicyT<T> p2(c, 1);
  load_params(p2, pre);
  AdamWConfig ac;
  ac.weight_decay = S("traj.weight_decay");
  AdamWT<T> opt(p2.params(), ac);
  const int steps = static_cast<int>(S("traj.steps"));
  std::vector<double> losses, norms;
  for (int s = 0; s < steps; ++s) {
    p2.zero_grad();
    Activations<T> a2;
    auto o2 = p2.forward(b, a2);
    OutputGrad<T> g2;
    losses.push_back(loss_and_grad(o2, pre, g2));
    p2.backward(a2, g2);
    norms.push_back(clip_grad_norm(p2.params(), S("traj.clip")));
    opt.step(p2.params(), S("traj.lr"));
  }
  expect_close(losses, G(pre + "traj.loss").v, traj_rtol, 0, pre + "trajectory loss");
  expect_close(norms, G(pre + "traj.grad_norm").v, traj_rtol, 0, pre + "trajectory grad norm");
  EXPECT_LT(losses.back(), losses.front()) << "the trajectory should learn";
  for (const auto& s : p2.params().slices()) {
    // The key bias has an exactly-zero true gradient (softmax is shift-invariant), so in float
    // Adam normalises pure roundoff into full-size steps: its final value is noise.
    if (sizeof(T) == 4 && s.name.find("attn.qkv.b") != std::string::npos) continue;
    std::vector<double> got(p2.params().data() + s.offset, p2.params().data() + s.offset + s.size);
    expect_close(got, G(pre + "traj.final." + s.name).v, traj_rtol, traj_rtol,
                 pre + "final." + s.name);
  }
}

TEST(Reference, FilmModelMatchesPyTorchInDouble) {
  check_case<double>("film/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ConcatModelMatchesPyTorchInDouble) {
  check_case<double>("concat/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualHeadModelMatchesPyTorchInDouble) {
  ASSERT_GT(config_of("residual/").residual_hidden, 0);
  check_case<double>("residual/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualGainModelMatchesPyTorchInDouble) {
  ASSERT_TRUE(config_of("gain/").residual_gain);
  check_case<double>("gain/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualGainReadingTheRawPreferenceMatchesPyTorchInDouble) {
  ASSERT_TRUE(config_of("gainw/").residual_raw_w);
  check_case<double>("gainw/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualGainReadingTheInstructionMatchesPyTorchInDouble) {
  ASSERT_TRUE(config_of("gaint/").residual_task);
  check_case<double>("gaint/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualGainWithATaskOffsetMatchesPyTorchInDouble) {
  const PolicyConfig c = config_of("gainto/");
  ASSERT_TRUE(c.residual_task_offset);
  ASSERT_FALSE(c.residual_task);
  check_case<double>("gainto/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, ResidualGainWithATaskOffsetAndSlopeMatchesPyTorchInDouble) {
  const PolicyConfig c = config_of("gaints/");
  ASSERT_TRUE(c.residual_task_offset && c.residual_task_slope);
  check_case<double>("gaints/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, LinearResidualGainWithATaskOffsetAndSlopeMatchesPyTorchInDouble) {
  const PolicyConfig c = config_of("gainlin/");
  ASSERT_TRUE(c.residual_linear && c.residual_task_offset && c.residual_task_slope);
  check_case<double>("gainlin/", 1e-9, 1e-11, 1e-8);
}
TEST(Reference, FloatBuildMatchesPyTorchToFloatPrecision) {
  check_case<float>("film/", 2e-4, 2e-5, 2e-3);
}

}  // namespace
}  // namespace sieve::policy
