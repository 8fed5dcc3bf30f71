// Parsing of evaluation-grid entries written as text, shared by `sieve eval` (flags) and the
// server's evaluation jobs (JSON): perturbations ("none", "light:3", "light:3+layout:1") and
// preferences (a word the preference parser knows, such as "carefully", or weights "0.3,0.7").
// Every function throws std::invalid_argument with a message a user can act on.
#pragma once
#include <string>
#include <vector>

#include "eval/eval.h"
#include "sim/perturb.h"

namespace sieve::eval {

// The non-empty parts of `text` between separators ("0.3,,0.5" -> {"0.3", "0.5"}).
std::vector<std::string> split_list(const std::string& text, char sep);

// One grid entry: "none", "kind:severity", or kinds joined with '+' (or ',') into one
// combined perturbation, e.g. "light:3+camera:2".
sim::Perturbation parse_perturbation_entry(const std::string& text);

// The command-line list: entries separated by ';'; within an entry, a '+' combines kinds,
// and a plain comma list of single kinds gives one entry per kind ("none,light:3").
std::vector<sim::Perturbation> parse_perturbation_list(const std::string& text);

// A preference given as a word or phrase ("carefully", "very rapidly"; "balanced" is
// (0.5, 0.5)) or as two weights "0.3,0.7" (normalised to sum 1). The label is the text.
PreferenceSpec parse_preference_item(const std::string& text);

// Two non-negative weights with a positive sum, normalised; label "a,b" as given (%g).
PreferenceSpec preference_from_weights(double efficiency, double safety);

// The command-line list: items separated by ';' ("rapidly;0.5,0.5;carefully").
std::vector<PreferenceSpec> parse_preference_list(const std::string& text);

}  // namespace sieve::eval
