// The papers' comparisons, side by side, from the files a `sieve reproduce` folder holds:
// evaluation reports (tables/<name>.json, as `sieve eval --json` and `sieve front --json`
// write them) and GRPO runs' metrics (runs/<name>/metrics.jsonl). Each table joins the
// rows whose files exist and is left out when fewer than two do, so a partial --full report
// (resumed over several sessions) shows what has been measured so far.
//
//   - stage I's steps: test success per suite after each training step;
//   - PARL-VLA Table 1: success under each perturbation, pruning-aware against full-token
//     training and evaluation-only (FastV-style) pruning, with the differences in points;
//   - PARL-VLA Table 3: success at keep 0.3 / 0.4 / 0.5, mean and worst, curriculum against
//     fixed budgets;
//   - PARL-VLA Fig. 3: approximate KL and clip fraction of replayed, full-token and
//     mismatched-budget updates, with their test success;
//   - MO-VLA Table 1 / Fig. 2: success, hypervolume and expected utility over the five
//     preference words for every stage-II variant, whether the returns move monotonically
//     with the words, and the shipped policy's returns per word.
#pragma once
#include <nlohmann/json.hpp>
#include <string>

namespace sieve::learn {

// Markdown (level-3 headings) of every comparison that has at least two rows in `dir`;
// "" when none has. Throws std::runtime_error naming the file when a report that exists
// cannot be read.
std::string comparison_markdown(const std::string& dir);

// The mean of `key` ("hypervolume", "expected_utility") over an evaluation report's fronts
// (one per task); 0 when it has none.
double mean_of_fronts(const nlohmann::json& report, const char* key);

}  // namespace sieve::learn
