// PNG plots of Pareto fronts and training curves, drawn with OpenCV and written by the PNG
// encoder (png.h).
#pragma once
#include <array>
#include <string>
#include <vector>

namespace sieve::image {

// One front's panel: its title (e.g. the task, perturbation, keep ratio, hypervolume and
// expected utility), and a point (efficiency, safety) per preference with its label.
struct FrontPlot {
  std::string title;
  std::vector<std::array<double, 2>> points;
  std::vector<std::string> labels;  // one per point
};
// One panel per front, four to a row: efficiency vs safety, the points joined in order and
// labelled.
void write_fronts_png(const std::vector<FrontPlot>& fronts, const std::string& path);

// Line plot of named series over x (e.g. approximate KL per iteration of several runs).
struct Series {
  std::string name;
  std::vector<double> x, y;
  std::vector<double> err;  // empty, or one half-length per point: a bar from y - err to y + err
};
// markers: a dot at every point too (series of a few points, such as returns per preference).
// The legend sits right of the axes, so it never hides a line; the k-th series has the k-th of
// twelve colours, and from the thirteenth on the colours repeat with square markers.
void write_lines_png(const std::vector<Series>& series, const std::string& title, const std::string& ylabel,
                     const std::string& path, const std::string& xlabel = "iteration", bool markers = false);

// Several such plots stacked in one PNG, each with its own axes (e.g. efficiency and safety
// returns per preference, whose scales differ).
struct Panel {
  std::string title, ylabel, xlabel = "iteration";
  std::vector<Series> series;
  bool markers = false;
};
void write_panels_png(const std::vector<Panel>& panels, const std::string& path);

// The colour (BGR) of the k-th series of a line plot.
std::array<unsigned char, 3> series_colour(size_t k);

// A line plot's axes inside its panel: left edge, width and height in pixels; the legend lies
// to their right.
constexpr int kLineAxesLeft = 70, kLineAxesWidth = 460, kLineAxesHeight = 250;

}  // namespace sieve::image
