// Evaluation perturbations in the spirit of LIBERO-Plus, each with a severity 1-5:
//   light      key/fill light intensity, direction and colour, headlight intensity
//   background table, floor and wall textures and colours (evaluation-only set)
//   layout     object positions outside the training range, static distractor objects
//   camera     front camera pose (yaw, pitch about the table centre, distance)
//   distractor layout's distractor objects alone, objects where training put them, and
//              without collisions: a change of pixels only (LIBERO-Plus's `_add_N` layouts)
// Training randomisation (EnvConfig::train_randomize) draws from a separate, milder set:
// the training materials, small light and camera jitter, in-range positions only.
#pragma once
#include <string>
#include <vector>

namespace sieve::sim {

enum class PerturbKind { kLight = 0, kBackground, kLayout, kCamera, kDistractor };
constexpr int kNumPerturbKinds = 5;

const char* perturb_kind_name(PerturbKind k);
// "light", "background", "layout", "camera", "distractor".
const std::vector<std::string>& perturb_kind_names();

struct PerturbItem {
  PerturbKind kind;
  int severity;  // 1..5
};

struct Perturbation {
  std::vector<PerturbItem> items;
  // Severity of a kind, 0 when absent.
  int severity(PerturbKind k) const;
  bool empty() const { return items.empty(); }
  // Canonical text: "none" or kinds in fixed order, e.g. "light:3,camera:2".
  std::string to_string() const;
  // Parses "none", "" or "kind:severity[,kind:severity...]". Throws std::invalid_argument
  // with the valid kinds and range on bad input (unknown kind, severity not 1-5, repeats).
  static Perturbation parse(const std::string& text);
};

}  // namespace sieve::sim
