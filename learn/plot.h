// PNG plots of evaluation results and training curves, drawn with OpenCV.
#pragma once
#include <string>
#include <vector>

#include "eval/eval.h"

namespace sieve::learn {

// One panel per front (task, perturbation, keep): efficiency vs safety, a point per
// preference, labelled, with the front's hypervolume and expected utility.
void write_fronts_png(const eval::EvalReport& r, const std::string& path);

// Line plot of named series over x (e.g. approximate KL per iteration of several runs).
struct Series {
  std::string name;
  std::vector<double> x, y;
};
// markers: a dot at every point too (series of a few points, such as returns per preference).
void write_lines_png(const std::vector<Series>& series, const std::string& title, const std::string& ylabel,
                     const std::string& path, const std::string& xlabel = "iteration", bool markers = false);

}  // namespace sieve::learn
