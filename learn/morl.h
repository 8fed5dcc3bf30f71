// Multi-objective stage II (MO-VLA §3.3): the backbone of a stage-I policy is frozen and only
// the preference-conditioned action head learns, off-policy, from a replay buffer of cached
// backbone features. Twin vector critics Q(z, a, w) -> (efficiency, safety); the TD target
// comes from the target critic whose scalarised value w . Q is smaller (MO-VLA Eq. 18); the
// critics warm up with rare actor updates, then the actor updates every policy_delay critic
// updates; a BC term pulls the head towards the frozen stage-I head with a weight annealed
// from bc_start to bc_end. One preference w = (w_eff, 1 - w_eff), w_eff ~ U(0, 1), per episode.
//
// Variants ("variant"):
//   capql — SAC-style: sampled next action, entropy term alpha * log pi subtracted from every
//           objective of the target, actor loss alpha log pi - w . Q (CAPQL, A1a).
//   gpi   — TD3-style: next action tanh(mu') plus clipped Gaussian smoothing noise, no entropy,
//           actor loss -w . mean_i Q_i (the GPI-LS learner of A1b).
// Preferences ("weights"): "uniform" draws w_eff ~ U(0, 1) per episode; "linear_support" runs
// the GPI-LS outer loop (learn/linear_support.h): each iteration's episodes are dealt evenly,
// in shuffled order, over M = support ∪ top-4 corner weights ∪ the two extrema, then each
// weight's mean episode return joins the CCS. GPI-LS draws from M uniformly and drops an
// extremum once the CCS is optimal there; one conditioned head must keep serving both ends, so
// the extrema stay in M. A weight's mean mixes whichever tasks its episodes drew.
// "auto" (default) is linear_support for gpi and uniform for capql. The CCS is saved beside
// last.ckpt (linear_support.json) and restored on resume. "efficiency" and "safety" are the
// single-objective baselines: every episode at w = (1, 0), or at (0, 1); their end-of-run
// evaluation runs at that weight alone.
// Ablations: "head": "concat" (the head rebuilt with [z, e_w] concatenation instead of FiLM,
// trained from a fresh initialisation under the same BC term), "bc_reg": false, "warmup":
// false. A head of another kind than the stage-I one always starts fresh; "fresh_head": true
// starts a head of the same kind fresh too, so that FiLM and concat can be compared from the
// same start. The critic and actor see the executed part of each chunk (exec_steps actions); the
// rest of the chunk is held to the stage-I head by the BC term only.
//
// Remedies for a critic that is not yet worth following (docs/learning.md measures each):
//   "actor": "residual" — the stage-I head stays frozen and a residual branch learns on top of
//           it (policy.h: mu = mu_stage1 + residual_scale * tanh(r([z, e]))), zero at the start,
//           so iteration 0 is stage I exactly and no update moves the pre-tanh mean by more
//           than residual_scale (ResFiT). Only the branch's parameters train. "residual_gain":
//           the branch scales mu by 1 + residual_scale * tanh(r(e)), a gain that depends on the
//           preference alone, so every state's update moves one speed knob per preference.
//           "residual_raw_w": the branch reads the raw preference w beside the stage-I
//           embedding e, so it can tell preferences apart where a preference-blind stage I
//           maps every w to nearly the same e.
//           "residual_task" (with actor_loss "es"): the gain also reads the instruction as a bag
//           of its token ids, so each task gets its own speed per preference: a faster hand helps
//           the easy tasks' efficiency return and costs the hard ones successes, and one gain for
//           all can only trade the two off on average. Each pair's term backpropagates at its
//           own instruction.
//           "residual_task_offset" (with actor_loss "es"): the branch keeps its input [e, w] and a
//           separate linear map of the bag, zero at start, adds a speed offset per task before the
//           tanh; the preference's share of the gain stays its own.
//           "residual_linear" (with actor_loss "es"): the gain has no hidden layer; res1 reads the raw
//           preference w alone, so with the task offset and slope (which then adds w_eff times a
//           map of the bag) each task's pre-tanh gain is a line in w_eff (policy.h): monotone in
//           the preference by construction, its two ends
//           set by every pair of the task rather than by an MLP that the other preferences share.
//           "residual_task_slope" (with actor_loss "es"): and that share, res1's weighted sum, is
//           scaled per task by 1 + another zero-initialised map of the bag, so a task whose
//           successes fall with speed can keep its speed at every preference.
//   "relabel": f — a fraction f of every batch gets a fresh w_eff ~ U(0, 1): every transition
//           carries the vector reward, so it is a valid sample for every preference (for the
//           critics and the gradient-following actor; the advantage-weighted actor imitates
//           each action at the preference it was taken with).
//   "mc_updates": N — the first N critic updates regress both critics on the transitions'
//           discounted Monte-Carlo vector returns (at the preference the episode ran with)
//           instead of TD targets, so the critics are calibrated before the actor follows them.
//   "clip_targets": true — TD targets are clipped, per objective, to the range of the
//           Monte-Carlo returns in the buffer.
//   "actor_loss": "awr" — instead of following the critic's action gradient, the head regresses
//           onto the buffer's executed actions weighted by exp(awr_beta * A / std(A)) (clipped
//           at awr_clip; A = w . Q(z, a) - w . Q(z, pi(z, w)), the batch's advantages): it can
//           only move towards actions that were tried, so critic errors off the data cannot
//           pull it (AWR / AWAC, the floor of the reference's list).
//   "critics": N — an ensemble of N critics instead of the twins: each TD target takes the
//           smaller scalarised value of two target critics drawn afresh per update (REDQ), and
//           the advantage-weighted actor's advantages (and gpi's gradient) use the mean of all
//           N, whose error shrinks with N where the twins' mean of two is noisy.
//   "actor_loss": "es" — with the preference-only gain, an episodic search instead of critics:
//           the episodes come in antithetic pairs, one task, seed and preference each, run with
//           the gain's pre-tanh output shifted by +eps and by -eps (eps ~ N(0, es_sigma^2) per
//           action axis, shared by the chunk's steps). The same seed gives both the same scene
//           and the same action noise, so the scalarised return difference w . (R+ - R-)
//           measures what the shift did for that w. Each iteration moves the branch one Adam
//           step along the pairs' estimate of d(w . R)/d(gain), each pair at its own w
//           (antithetic evolution strategies on the gain's output, backpropagated into the
//           branch). Monte-Carlo returns of whole episodes, so no critic error enters; the
//           critics do not train (updates_per_iter is ignored) and the replay buffer stays empty.
//           The pairs' preferences are stratified over [0, 1] in each iteration.
//           "es_success": c adds c * (success+ - success-) to each difference: success as a
//           constraint with a fixed multiplier, whatever w. Without it the careful end may
//           trade successes for gentleness, since the success bonus is part of the efficiency
//           return alone and w weights it by w_eff. "es_axes": n shifts the first n action axes
//           only (3: the hand's motion; the gripper's command keeps gain 1, as no shift of it
//           is ever tried, so its part of the branch never moves). "es_relabel": M scores
//           each pair at M preferences, its own and M - 1 more spread evenly round [0, 1)
//           from it: a pair's vector return difference and success difference hold for every
//           w, so each w' gets the term w' . (R+ - R-) + c (S+ - S-) at the gain the branch
//           gives w'. It assumes the returns' slope in the gain's output is the same at w'
//           as at the gain the pair ran with, which holds while the gains of different
//           preferences stay close and the policy under the gain barely depends on w (a
//           preference-blind stage I); then every preference's step uses all P pairs, not
//           the few near it. Single-objective runs ("weights") score at their own weight.
//           "es_relabel_radius": r > 0 keeps that assumption local: the M - 1 further
//           preferences lie within r of the pair's own (w_p +- r j / (M / 2), j = 1 .. M / 2,
//           reflected into [0, 1]), so no preference learns from pairs run at a gain far from
//           its own. 0 (the default) spreads them round the whole of [0, 1).
//           "es_relabel_radius_end": r_end shrinks r on a cosine to r_end by the last iteration.
//   "bootstrap_gate": true — the TD target bootstraps from whichever of the stage-I and the
//           current head's next actions the target critics score higher for w (IBRL's choice,
//           here at bootstrap only: the exported policy acts without critics).
//
// A run directory holds config.json, metrics.jsonl, last.ckpt (head, critics, targets and
// optimiser moments; the replay buffer is not saved, so a resumed run refills it) and
// final.ckpt, whose manifest holds the end-of-run evaluation over the five preference words.
#pragma once
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace sieve::learn {

struct MorlConfig {
  std::string init;                // stage-I checkpoint (frozen backbone, prior head)
  std::vector<std::string> tasks;  // empty: every task
  std::string variant = "capql";   // capql | gpi
  std::string head = "film";       // film | concat
  bool fresh_head = false;         // start the head from a fresh initialisation, not from stage I
  std::string actor = "head";      // head | residual (see above)
  int residual_hidden = 256;
  double residual_scale = 0.2;
  bool residual_gain = false;      // the branch as a preference-only gain on mu (policy.h)
  bool residual_raw_w = false;     // the branch also reads the raw preference w (policy.h)
  bool residual_task = false;      // ... and the instruction's bag of token ids (es only)
  bool residual_task_offset = false;  // ... or a per-task offset added to the gain's pre-tanh (es only)
  bool residual_task_slope = false;   // ... and a per-task scale of its preference part (es only)
  bool residual_linear = false;       // the gain without a hidden layer: linear in w (es only)
  double relabel = 0.0;            // fraction of each batch relabelled with a fresh preference
  long mc_updates = 0;             // first critic updates on Monte-Carlo returns
  bool clip_targets = false;
  bool bootstrap_gate = false;
  std::string actor_loss = "q";    // q | awr | es
  double awr_beta = 1.0, awr_clip = 20.0;
  double es_sigma = 0.25;          // es: the pre-tanh gain shift's standard deviation
  double es_success = 0.0;         // es: the weight of a success in each pair's difference (see above)
  int es_axes = 4;                 // es: how many leading action axes are shifted (see above)
  int es_relabel = 1;              // es: the preferences each pair is scored at (see above)
  double es_relabel_radius = 0.0;  // es: > 0, how far from the pair's own they may lie (see above)
  // es, with es_relabel_radius > 0: in (0, es_relabel_radius], the radius falls on a cosine to it by
  // the last iteration, so the last iterations score each pair near its own preference only (a row
  // at w' != w_p scores the slope measured at the gain of w_p). -1 (default): a constant radius.
  // Measured (docs/learning.md, the falling relabel radius): it made both ends faster, not the
  // fast end slower.
  double es_relabel_radius_end = -1;
  // es: pair p of P runs at a preference drawn in stratum s of [0, 1] (s / P .. (s + 1) / P) and on
  // task p mod tasks. false: s = p, so when P is a multiple of the task count each task meets the
  // same strata in every iteration (two of 28 for 14 tasks and P 28); true: the strata are dealt
  // to the pairs in a fresh order each iteration, so every task meets every preference.
  bool es_shuffle = false;
  // es: 0 scales every row's return difference by one rms over all rows, so the rows whose
  // differences are widest (the fast preferences, where the efficiency return and its success
  // bonus swing most) set the step and a careful row's safety signal is a small part of it.
  // n >= 1: rows are grouped by the preference they are scored at into n equal bins of [0, 1],
  // each divided by its own bin's rms, so every part of [0, 1] has the same say (1: as 0).
  int es_norm_bins = 0;
  // es, with es_shuffle: false deals every task the same number of pairs. true deals them in
  // proportion to each task's spread of scaled row differences (a running mean over iterations,
  // every task at least one pair; Neyman's allocation), and weights each row by the even share
  // over its task's, so the step still estimates the mean over tasks: the tasks whose pairs
  // differ most (success flips) get the pairs, those that barely move give theirs up.
  bool es_pairs_by_spread = false;
  std::string weights = "auto";    // auto | uniform | linear_support | efficiency | safety
  bool bc_reg = true, warmup = true;
  long iterations = 40;            // collect, then update
  int episodes_per_iter = 14;
  int updates_per_iter = 300;
  int batch = 128;
  double gamma = 0.98, tau = 0.005, alpha = 0.01;
  double lr_actor = 1e-4, lr_critic = 3e-4;
  // >= 0: the actor's rate falls on a cosine from lr_actor (first iteration) to lr_actor_end
  // (last), so that the final iterate is not the noisiest; -1: constant lr_actor.
  double lr_actor_end = -1;
  long warmup_updates = 3000;      // critic updates with rare actor updates
  int warmup_actor_every = 20;
  int policy_delay = 2;
  double bc_start = 1.0, bc_end = 0.1;
  double keep_ratio = 0.5;
  double init_log_std = -1.6;      // exploration noise of the head at the start (stage I never trains it)
  int exec_steps = 2;
  long buffer = 200000;
  int critic_hidden = 256;
  int critics = 2;                 // twin critics, or an ensemble (see above)
  int workers = 2;
  int eval_episodes = 5;           // per task and preference word at the end; 0: skip
  uint64_t seed = 7;

  static MorlConfig from_json(const nlohmann::json& j);
  nlohmann::json to_json() const;
};

// Trains (or resumes) into run_dir; returns the final checkpoint's path. stop_at as train_bc.
std::string train_morl(const MorlConfig& cfg, const std::string& run_dir, bool quiet = false, long stop_at = -1);

// The efficiency weight at which the search scores row m (0 .. M - 1) of a pair run at w_eff w,
// for es_relabel M and es_relabel_radius r (see MorlConfig): m = 0 is w itself.
float es_relabel_weight(float w, int m, int M, double r);

// The strata (0 .. P - 1) that pairs 0 .. P - 1 of iteration it run in: pair p in stratum p, or
// with shuffle that iteration's own permutation of the strata (from seed and it).
std::vector<int> es_strata(uint64_t seed, long it, int P, bool shuffle);

// What each of the search's rows is divided by, for rows scored at w_eff w[i] with return
// differences d[i] and es_norm_bins bins (see MorlConfig): the rms of d over all rows (bins 0) or
// over the rows of w[i]'s bin. 0 where that rms is 0 (such rows take no step).
std::vector<double> es_row_scales(const std::vector<float>& w, const std::vector<double>& d, int bins);

// es_pairs_by_spread: P pairs dealt over tasks in proportion to spread (largest remainders, every
// task at least one; tasks whose spread is not yet known, <= 0, count as the widest known, or
// all alike when none is). Needs P >= spread.size() >= 1.
std::vector<int> es_task_pairs(const std::vector<double>& spread, int P);

}  // namespace sieve::learn
