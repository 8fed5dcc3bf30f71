// The Sieve policy: a small vision-language-action model that is pruning-aware (PARL-VLA
// §4.2) and preference-conditioned (MO-VLA §3.2).
//
//   images (B, views, S, S, 3) -> 8x8 patch tokens + position + view embeddings  (N per sample)
//   PARL-VLA scorer (W_q, W_k, gated pooling, cosine) -> hard top-k (+ recorded noise),
//     straight-through gradient through a temperature softmax; the sequence is shortened
//   [BOS, kept visual, instruction words, state, H action queries] -> pre-norm transformer
//   z = final-LN outputs of the H action queries, concatenated (B, H*d)
//   MO-VLA head: preference encoder (2-layer MLP to pref_embed) -> FiLM (identity at init)
//     around a head_hidden1 -> head_hidden2 MLP; mu (B, H*A); mean = tanh(mu); a learned
//     state-independent log_std (H*A) for the squashed Gaussian.
//   Optional residual branch (residual_hidden > 0; stage II's residual policy, ResFiT):
//     mu = mu_head + residual_scale * tanh(res1(relu(res0([z, e])))), e the preference
//     embedding; res1 starts at zero, so a residual policy starts as its stage-I head exactly.
//     residual_gain: mu = mu_head * (1 + residual_scale * tanh(res1(relu(res0(e))))) instead, a
//     gain per action dimension that depends on the preference alone (a speed knob, not a path).
//     residual_raw_w: the branch also reads the raw preference w beside e ([z, e, w] or [e, w]),
//     for a stage I whose embedding e barely moves with w (a preference-blind BC start).
//     residual_task: the branch's input also ends with the instruction as a bag of its token ids
//     (vocab_size values, 1 where the id occurs), so a gain can differ by task: one speed knob
//     per preference and instruction, still constant over an episode.
//     residual_task_offset: the branch's input stays [e, w]; instead a separate linear map of the
//     bag, head.res_task (no bias, zero at start), is added to res1's output before the tanh: a
//     speed offset per task on top of a gain the preference alone sets, so the task cannot
//     crowd the preference out of the branch's hidden layer.
//     residual_task_slope: res1's weighted sum (the part that moves with the preference, before
//     res1's bias) is scaled by 1 + head.res_slope(t), another zero-initialised map of the bag
//     with no bias, so each task gets its own share of the preference's speed change too (at -1
//     a task's gain no longer moves with w). The search's shifts of res1's bias stay exact.
//     residual_linear (a gain only): the branch has no hidden layer; res1 reads the raw preference
//     w alone (head.res0 is absent, residual_hidden only marks the branch present), so its pre-tanh
//     output is linear in w. With it residual_task_slope adds w_eff * res_slope(t) instead of
//     scaling: with the task offset, res1.b + res_task(t) + res1.w w + w_eff res_slope(t) is a line
//     in w_eff per task and axis whose offset and slope each move as fast as a bag's map can (a
//     scale of res1.w w could not give a task a slope before res1.w had one), and which no
//     preference can bend for the others.
//   Optional goal head (goal_head; BC's aux_goal): goal = head.goal(z), the point (xyz) where the
//     demonstration ends, regressed as an auxiliary target: it asks z where the instruction
//     points on every step, not only where the action labels differ. Acting never reads it.
//
// Forward is const and writes everything backward needs into a caller-owned Activations,
// so one PolicyT may serve many threads, each with its own Activations. backward() and
// the optimiser touch the parameter gradients: one trainer thread at a time. A batch is
// split into sub-batches (Activations::batch_parts, or one per OpenMP thread), each run
// serially on one thread, and backward sums the parts' gradients in part order.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "policy/layers.h"
#include "policy/tensor.h"

namespace sieve::policy {

enum class HeadKind : int { kFilm = 0, kConcat = 1 };
enum class Ranking : int { kLearned = 0, kFastV = 1 };

// Architecture. Defaults are chosen for 2 CPU cores by measurement (policy/README.md):
// d_model 64 x 4 layers trains a batch of 32 about 2x faster than 128 x 4; the head keeps
// MO-VLA's widths (512 -> 256, preference embedding 128).
struct PolicyConfig {
  int image_size = 64;  // square views, pixels
  int patch_size = 8;   // 8x8 patches -> 64 tokens per 64x64 view
  int num_views = 2;    // front, wrist
  int d_model = 64;
  int num_layers = 4;
  int num_heads = 4;
  int mlp_ratio = 4;
  int vocab_size = 64;  // >= tokenizer size
  int max_instr_len = 16;
  int state_dim = 4;       // end-effector xyz + gripper opening
  int action_dim = 4;      // dx, dy, dz, grip
  int chunk = 4;           // H action-query tokens / actions per chunk
  int pref_dim = 2;        // K objectives (efficiency, safety)
  int prune_dim = 32;      // width of the W_q / W_k scoring space
  double prune_tau = 0.1;  // temperature of the straight-through softmax
  HeadKind head = HeadKind::kFilm;
  int pref_embed = 128;    // preference encoder width (MO-VLA: 128)
  int head_hidden1 = 512;  // MO-VLA: 512 -> 256
  int head_hidden2 = 256;
  double log_std_init = -1.0;
  int residual_hidden = 0;      // > 0: the residual branch's width (0: none, the shipped model)
  double residual_scale = 0.2;  // bound on the residual's shift of the pre-tanh mean
  bool residual_gain = false;   // the branch scales mu by a preference-only gain instead
  bool residual_raw_w = false;  // the branch's input ends with the raw preference w (pref_dim values)
  bool residual_task = false;   // ... and then with the instruction's bag of token ids (vocab_size values)
  bool residual_task_offset = false;  // a gain branch adds a linear map of the bag to its pre-tanh output
  bool residual_task_slope = false;   // ... and scales res1's weighted sum by 1 + another map of the bag
  bool residual_linear = false;       // a gain branch without a hidden layer: res1 reads w alone
  bool goal_head = false;       // the auxiliary goal head (a training signal; acting ignores it)
  int fastv_layer =
      1;  // FastV ranking: attention of layer fastv_layer-1 prunes the input of fastv_layer

  int patches_per_side() const { return image_size / patch_size; }
  int patches_per_view() const { return patches_per_side() * patches_per_side(); }
  int num_visual() const { return num_views * patches_per_view(); }
  int patch_dim() const { return patch_size * patch_size * 3; }
  int z_dim() const { return chunk * d_model; }
  int act_dim() const { return chunk * action_dim; }  // flattened action chunk
  // The residual branch's input width: [z, e, w, t] less z for a gain, less w without residual_raw_w,
  // less the instruction's bag t without residual_task.
  int residual_z_in() const { return residual_gain ? 0 : z_dim(); }  // the features' share of the branch's input
  int residual_task_in() const { return residual_task ? vocab_size : 0; }
  // Whether the residual branch reads the instruction's bag (as an input or through the offset).
  bool reads_task() const {
    return residual_hidden > 0 && (residual_task || residual_task_offset || residual_task_slope);
  }
  // res1's input width: the hidden layer's, or pref_dim for a linear branch (which has no res0).
  int residual_res1_in() const { return residual_linear ? pref_dim : residual_hidden; }
  int residual_in() const {  // res0's input width
    return residual_z_in() + pref_embed + (residual_raw_w ? pref_dim : 0) + residual_task_in();
  }
  static constexpr int kGoalDim = 3;                   // the goal head's output: xyz
  // Throws std::invalid_argument naming the first inconsistent field.
  void validate() const;
  bool operator==(const PolicyConfig& o) const;
};

// Fully determines which visual tokens a sample keeps: the same PruneConfig (and the same
// weights and inputs) replays the same kept set.
struct PruneConfig {
  double keep_ratio = 1.0;  // in (0, 1]; k = max(1, floor(keep_ratio * N))
  int k = -1;               // if >= 0, an explicit budget (clamped to [1, N]); overrides ratio
  bool noise = false;       // add U(-sigma/2, sigma/2) to the scores (training exploration)
  double sigma = 0.0;
  uint64_t seed = 0;                    // noise of token n is a pure function of (seed, n)
  Ranking ranking = Ranking::kLearned;  // kFastV: evaluation-only baseline (no backward)
  int resolve_k(int n_visual) const;
};

// One batch of observations. Images: exactly one of images_u8 / images_f is non-empty,
// laid out (B, views, S, S, 3) row-major; u8 in 0..255, float in [0, 1].
struct PolicyBatch {
  int batch = 0;
  std::vector<uint8_t> images_u8;
  std::vector<float> images_f;
  std::vector<std::vector<int32_t>> tokens;  // per sample; truncated to max_instr_len
  std::vector<float> state;                  // (B, state_dim)
  std::vector<float> pref;                   // (B, pref_dim)
  std::vector<PruneConfig> prune;            // size 1 (shared) or B
};

// Samples [b0, b1) of a batch (every per-sample field; a shared pruning config stays shared).
PolicyBatch slice_batch(const PolicyBatch& bt, int b0, int b1);

// An instruction's bag of token ids, as a residual_task branch reads it: vocab_size values, 1
// where the id occurs among the first max_instr_len tokens, else 0. Ids outside the vocabulary
// throw std::invalid_argument.
std::vector<float> instruction_bag(const std::vector<int32_t>& tokens, const PolicyConfig& c);

template <typename T>
struct HeadCache {
  int B = 0;
  std::vector<T> z, w, e1p, e1, e, f0, f1, in0, h0, t0, r0, h1, t1, r1, mu, mean;
  std::vector<T> rin, rh_pre, rh, ro, mub;  // residual branch: [z, e, w, t] (less z, w, t as configured), res0 out, relu, tanh(res1 out), head's mu
  std::vector<T> tin;                       // residual_task_offset / _slope: the bags (B, vocab_size)
  std::vector<T> ru, rs;                    // residual_task_slope: res1's weighted sum and the slope map's output
};

template <typename T>
struct LayerActs {
  bool trimmed = false;      // last block: rows after attention are the B*H query rows only
  std::vector<int> att_off;  // (B+1) offsets into att
  std::vector<T> ln1, ln1_mean, ln1_rstd, qkv, att, atty, x1, ln2, ln2_mean, ln2_rstd, fch,
      fch_gelu, x2;
};

// Everything forward computes and backward reads. Reusable across calls (buffers keep
// their capacity). One per thread.
template <typename T>
struct Activations {
  int B = 0;
  bool fastv = false;
  std::vector<int> seq_off;            // (B+1) packed row offsets of each sample's sequence
  std::vector<int> instr_off;          // (B+1) offsets into the packed instruction rows
  std::vector<int> kcount;             // (B) kept visual tokens per sample
  std::vector<std::vector<int>> kept;  // (B) kept indices, ascending, in [0, N)
  std::vector<int32_t> tok;            // packed instruction ids
  std::vector<T> patches;              // (B*N, patch_dim)
  std::vector<T> vis;                  // (B*N, d) visual tokens before pruning
  std::vector<T> instr;                // (sumL, d) instruction embeddings
  std::vector<T> state;                // (B, state_dim)
  std::vector<T> scores;               // (B, N) scorer output s (or FastV attention)
  std::vector<T> noisy;                // (B, N) s + u
  std::vector<T> soft;                 // (B, N) softmax(noisy / tau)
  std::vector<ScorerCache<T>> scorer;  // (B)
  std::vector<T> x0;                   // (rows, d) assembled sequence
  std::vector<LayerActs<T>> layers;
  std::vector<T> zq, lnf_mean, lnf_rstd;  // (B*H, d) query rows before the final LN
  HeadCache<T> head;
  double flops = 0;  // matmul FLOPs of the last forward (2 per multiply-add)
  int rows() const { return seq_off.empty() ? 0 : seq_off.back(); }
  // Sub-batches forward splits a batch into (at most B): 0 is one per OpenMP thread; > 0
  // exactly this many, whatever the thread count (threads then take parts in turn). A
  // gradient's bits depend on the split, so trainers fix it: their bytes then do not depend
  // on the machine's cores.
  int batch_parts = 0;
  // Data-parallel split (top level only): sub-batch t covers samples [part_off[t], part_off[t+1])
  std::vector<Activations<T>> parts;
  std::vector<int> part_off;
  mutable std::vector<std::vector<T>> grad_parts;  // per-thread gradient scratch (backward)
  mutable std::vector<T> scratch;                  // attention backward scratch
  struct Work {
    std::vector<T> dx, dx1, dln, dfcg, dfc, datty, dqkv, dvis;
  };
  mutable Work work;  // backward's large temporaries, kept between calls
};

// Outputs of a forward pass (all float regardless of T where the caller wants them).
template <typename T>
struct PolicyOutput {
  int B = 0;
  std::vector<T> mean;                 // (B, H*A) tanh(mu): the deterministic action chunk
  std::vector<T> mu;                   // (B, H*A) pre-tanh mean of the squashed Gaussian
  std::vector<T> log_std;              // (H*A) shared by every sample
  std::vector<T> z;                    // (B, H*d) backbone features (critic / stage-II input)
  std::vector<T> goal;                 // (B, 3) the goal head's output (empty without one)
  std::vector<std::vector<int>> kept;  // (B) kept visual token indices, ascending
  std::vector<std::vector<T>> scores;  // (B, N) relevance scores before noise
};

// dL/d(outputs). Empty vectors mean zero.
template <typename T>
struct OutputGrad {
  std::vector<T> d_mean;     // (B, H*A) w.r.t. tanh(mu)
  std::vector<T> d_mu;       // (B, H*A) w.r.t. mu directly (e.g. Gaussian log-prob)
  std::vector<T> d_log_std;  // (H*A)
  std::vector<T> d_z;        // (B, H*d) w.r.t. the backbone features
  std::vector<T> d_goal;     // (B, 3) w.r.t. the goal head's output (a policy with one)
};

template <typename T>
class PolicyT {
 public:
  // Parameters initialised from `seed` (GPT-2-style normal(0.02) for the backbone, 1/sqrt(fan_in)
  // for the head, FiLM generators zero so FiLM starts as the identity).
  explicit PolicyT(const PolicyConfig& cfg, uint64_t seed = 1);
  const PolicyConfig& config() const { return cfg_; }
  ParamBuffer<T>& params() { return p_; }
  const ParamBuffer<T>& params() const { return p_; }
  void zero_grad() { p_.zero_grad(); }

  // Full forward. Shapes are checked (std::invalid_argument). `act` receives the cache
  // for backward (required; reuse it across calls to avoid allocation).
  PolicyOutput<T> forward(const PolicyBatch& batch, Activations<T>& act) const;
  // Accumulates parameter gradients for dL/d(outputs) of the forward that filled `act`.
  // Throws std::logic_error for a FastV-ranked forward (evaluation-only).
  // straight_through = false treats the selection as a constant (the exact gradient of the
  // hard forward, which gives the scorer no gradient): used by finite-difference tests and
  // as a frozen-scorer ablation.
  void backward(const Activations<T>& act, const OutputGrad<T>& g, bool straight_through = true);

  // The action head alone on backbone features (MO-VLA stage II, frozen backbone).
  //   z (B, H*d), w (B, pref_dim) -> mu (B, H*A) and mean = tanh(mu), in `cache`.
  //   task (B, vocab_size): the instructions' bags (instruction_bag), required exactly when the
  //   residual branch reads them (residual_task, residual_task_offset or _slope; std::invalid_argument
  //   otherwise).
  void head_forward(const T* z, const T* w, int B, HeadCache<T>& cache, const T* task = nullptr) const;
  // d_mu (B, H*A) (may be null) and d_mean (may be null) -> head parameter grads (+=),
  // and dz (B, H*d, +=) if non-null. d_res_pre (B, H*A; may be null) is a gradient with
  // respect to the residual branch's pre-tanh output, res1(...), added to what d_mu sends
  // there (stage II's episodic gain search estimates it directly).
  void head_backward(const HeadCache<T>& cache, const T* d_mu, const T* d_mean, T* dz, const T* d_res_pre = nullptr);

  // Parameter names of the action head start with this prefix (for head-only updates).
  static constexpr const char* kHeadPrefix = "head.";
  // Parameter names of the residual branch start with this prefix (stage II trains them alone).
  static constexpr const char* kResidualPrefix = "head.res";
  // Parameter names of the goal head (BC's aux_goal) start with this prefix.
  static constexpr const char* kGoalPrefix = "head.goal";

 private:
  struct Lin {
    size_t w = 0, b = 0;
    int in = 0, out = 0;
  };
  struct LN {
    size_t g = 0, b = 0;
  };
  struct Block {
    LN ln1, ln2;
    Lin qkv, proj, fc, fc2;
  };
  Lin add_lin(const std::string& name, int in, int out, bool bias = true);
  LN add_ln(const std::string& name, int d);
  void init(uint64_t seed);
  void check_batch(const PolicyBatch& b) const;
  void forward_serial(const PolicyBatch& b, Activations<T>& a) const;
  void backward_serial(const Activations<T>& a, const OutputGrad<T>& g, bool straight_through,
                       T* grad_base) const;
  void run_blocks_backward(const Activations<T>& a, std::vector<T>& dx, T* grad_base) const;
  void select_and_assemble_backward(const Activations<T>& a, const std::vector<T>& dx, bool straight_through,
                                    std::vector<T>& dvis, std::vector<T>& dinstr, T* grad_base) const;
  void embed_backward(const Activations<T>& a, const std::vector<T>& dvis, const std::vector<T>& dinstr,
                      T* grad_base) const;
  void head_backward_impl(const HeadCache<T>& c, const T* d_mu, const T* d_mean, T* dz,
                          T* grad_base, const T* d_res_pre = nullptr) const;
  void embed(const PolicyBatch& b, Activations<T>& a) const;
  void select_and_assemble(const PolicyBatch& b, Activations<T>& a,
                           const std::vector<PruneConfig>& pc) const;
  void assemble(Activations<T>& a, std::vector<T>& x) const;
  void run_blocks(Activations<T>& a, const std::vector<T>& x_in, int l0, int l1) const;
  void fastv_forward(const PolicyBatch& b, Activations<T>& a,
                     const std::vector<PruneConfig>& pc) const;
  const T* P(size_t i) const { return p_.ptr(i); }
  T* G(T* grad_base, size_t i) const { return grad_base + p_.slice(i).offset; }

  PolicyConfig cfg_;
  ParamBuffer<T> p_;
  // slice indices
  Lin patch_;
  size_t pos_ = 0, view_ = 0, tok_ = 0, ipos_ = 0, bos_ = 0, query_ = 0;
  Lin state_;
  size_t wq_ = 0, wk_ = 0, wg_ = 0, bg_ = 0;
  std::vector<Block> blocks_;
  LN lnf_;
  Lin pe1_, pe2_, fc0_, fc1_, out_, film0_, film1_, res0_, res1_, rtask_, rslope_, goal_;
  size_t log_std_ = 0;
};

using Policy = PolicyT<float>;

}  // namespace sieve::policy
