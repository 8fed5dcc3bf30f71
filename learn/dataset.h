// Demonstrations as training data for the policy: loading a folder of .demo files, the
// instruction vocabulary, and behaviour-cloning batches (observation -> action chunk).
#pragma once
#include <string>
#include <vector>

#include "policy/policy.h"
#include "policy/tokenizer.h"
#include "sim/demos.h"
#include "sim/task.h"

namespace sieve::learn {

// The tokenizer over every instruction and paraphrase of every task (the vocabulary a
// policy trained here knows).
policy::Tokenizer task_tokenizer();

struct DemoSet {
  struct Ref {
    int episode;
    int t;
  };
  std::vector<sim::DemoEpisode> episodes;
  std::vector<Ref> samples;  // every step of every episode
  int image_size = 0;

  // Loads every *.demo file in `dirs`, one folder or several separated by commas (each
  // folder's files sorted by name, folders in the order given). Throws std::runtime_error
  // if a folder has none or their image sizes differ. only_success keeps successful
  // episodes only.
  static DemoSet load_dir(const std::string& dirs, bool only_success = true);
  // Appends episodes (e.g. relabelled rollouts) and their steps. Throws std::runtime_error
  // if their image size differs from the set's.
  void add(std::vector<sim::DemoEpisode> eps);
};

// The tasks a set holds, sorted by name.
std::vector<std::string> demo_tasks(const DemoSet& data);

// Preference a demonstration shows: (w_eff, 1 - w_eff) from its expert style.
std::array<float, 2> demo_preference(const sim::DemoEpisode& e);

// One behaviour-cloning batch: policy inputs and the target chunk a_t .. a_{t+H-1}
// (targets clipped to +-0.98 so tanh can reach them; steps past the episode end masked).
struct BcBatch {
  policy::PolicyBatch batch;
  std::vector<float> target;  // (B, H*A)
  std::vector<float> mask;    // (B, H*A) 1 or 0
  // The goal head's target: where the sample's episode ends (its last recorded xyz), and 1
  // where that end is the success (not a failed episode, nor a recorded opening), else 0.
  std::vector<float> goal;       // (B, 3)
  std::vector<float> goal_mask;  // (B)
};

// What make_bc_batch draws per sample (BcConfig's fields of the same names). Keep ratios come
// from U(keep_lo, keep_hi) ("across the spectrum"); noise_sigma > 0 adds the pruner's
// recorded-seed perturbation; shift_pixels > 0 translates each view by (dx, dy) drawn from
// [-shift, shift]^2 (edges replicated); state_dropout > 0 zeroes a sample's state with that
// probability. These draw from rng only when on, so a batch without them is the same as before
// they existed. random_preference gives each sample w_eff ~ U(0, 1) instead of its
// demonstration's style (drawn from rng too).
struct BatchDraws {
  double keep_lo = 0.25, keep_hi = 1.0;
  double noise_sigma = 0.0;
  int shift_pixels = 0;
  bool random_preference = false;
  double state_dropout = 0.0;
};
BcBatch make_bc_batch(const DemoSet& data, const std::vector<int>& sample_ids,
                      const policy::Tokenizer& tok, const policy::PolicyConfig& cfg, sim::Rng& rng,
                      const BatchDraws& draws = {});

// Samples [b0, b1) of a batch, targets and masks with them: one part of a data-parallel step.
BcBatch bc_rows(const BcBatch& b, int b0, int b1);

// Copies an S x S RGB image translated by (dx, dy) pixels: out(x, y) = in(x - dx, y - dy),
// coordinates clamped to the image (edge replication).
void shift_image(const uint8_t* in, uint8_t* out, int S, int dx, int dy);

}  // namespace sieve::learn
