// PNG plots of Pareto fronts and training curves, drawn with OpenCV. See plot.h.
#include "image/plot.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "image/png.h"

namespace sieve::image {

namespace {

const cv::Scalar kColours[] = {{200, 80, 30}, {40, 140, 40}, {30, 30, 200}, {160, 40, 160}, {20, 150, 200}, {90, 90, 90}};
// Line plots: twelve colours that stay apart on white and from the black axes (BGR).
constexpr int kLineColours = 12;
const cv::Scalar kLine[kLineColours] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},
                                        {189, 103, 148}, {75, 86, 140}, {194, 119, 227}, {127, 127, 127},
                                        {34, 189, 188}, {207, 190, 23}, {0, 128, 128},  {120, 200, 160}};
constexpr int kPanelW = 560, kPanelH = 360, kLegendW = 240;

void save(const cv::Mat& bgr, const std::string& path) { write_png(path, bgr, PixelOrder::kBgr); }

struct Axes {
  cv::Rect r;
  double x0, x1, y0, y1;
  double pad_x = 0, pad_y = 0;  // the room spared inside each end; the ticks span the rest
  // A value's place along the axis, 0..1 inside it, held to [-1, 2] so that extreme or
  // non-finite values (a diverged loss) never reach the drawing as wild integers.
  static double frac(double v, double lo, double hi) {
    double t = (v - lo) / (hi - lo);
    return std::isfinite(t) ? std::clamp(t, -1.0, 2.0) : 0.0;
  }
  cv::Point map(double x, double y) const {
    return {r.x + static_cast<int>(frac(x, x0, x1) * r.width),
            r.y + r.height - static_cast<int>(frac(y, y0, y1) * r.height)};
  }
};

void draw_axes(cv::Mat& img, const Axes& a, const std::string& xl, const std::string& yl, const std::string& title) {
  cv::rectangle(img, a.r, {0, 0, 0}, 1);
  char buf[64];
  const double tx0 = a.x0 + a.pad_x, tx1 = a.x1 - a.pad_x, ty0 = a.y0 + a.pad_y, ty1 = a.y1 - a.pad_y;
  for (int i = 0; i <= 4; ++i) {
    double x = tx0 + (tx1 - tx0) * i / 4, y = ty0 + (ty1 - ty0) * i / 4;
    std::snprintf(buf, sizeof buf, "%.3g", x);
    cv::putText(img, buf, {a.map(x, a.y0).x - 10, a.r.y + a.r.height + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.35, {0, 0, 0});
    std::snprintf(buf, sizeof buf, "%.3g", y);
    cv::putText(img, buf, {a.r.x - 38, a.map(a.x0, y).y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.35, {0, 0, 0});
  }
  cv::putText(img, xl, {a.r.x + a.r.width / 2 - 30, a.r.y + a.r.height + 30}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0});
  cv::putText(img, yl, {a.r.x - 40, a.r.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0});
  cv::putText(img, title, {a.r.x, a.r.y - 22}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1, cv::LINE_AA);
}

}  // namespace

void write_fronts_png(const std::vector<FrontPlot>& fronts, const std::string& path) {
  const int pw = 320, ph = 260, cols = 4;
  int n = static_cast<int>(fronts.size());
  int rows = std::max(1, (n + cols - 1) / cols);
  cv::Mat img(rows * ph, std::min(n, cols) * pw + 1, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int i = 0; i < n; ++i) {
    const auto& f = fronts[i];
    Axes a{{(i % cols) * pw + 50, (i / cols) * ph + 50, pw - 70, ph - 95}, 0, 0, 0, 0};
    double xmin = 1e9, xmax = -1e9, ymin = 1e9, ymax = -1e9;
    for (auto& p : f.points) {
      xmin = std::min(xmin, p[0]);
      xmax = std::max(xmax, p[0]);
      ymin = std::min(ymin, p[1]);
      ymax = std::max(ymax, p[1]);
    }
    double px = std::max(0.5, (xmax - xmin) * 0.15), py = std::max(0.5, (ymax - ymin) * 0.15);
    a.x0 = xmin - px;
    a.x1 = xmax + px;
    a.y0 = ymin - py;
    a.y1 = ymax + py;
    draw_axes(img, a, "efficiency return", "safety return", f.title);
    for (size_t j = 0; j < f.points.size(); ++j) {
      auto pt = a.map(f.points[j][0], f.points[j][1]);
      if (j > 0) cv::line(img, a.map(f.points[j - 1][0], f.points[j - 1][1]), pt, {180, 180, 180}, 1, cv::LINE_AA);
      cv::circle(img, pt, 4, kColours[j % 6], -1, cv::LINE_AA);
      cv::putText(img, f.labels[j], pt + cv::Point(5, -5), cv::FONT_HERSHEY_SIMPLEX, 0.33, kColours[j % 6], 1, cv::LINE_AA);
    }
  }
  save(img, path);
}

std::array<unsigned char, 3> series_colour(size_t k) {
  const cv::Scalar& c = kLine[k % kLineColours];
  return {static_cast<unsigned char>(c[0]), static_cast<unsigned char>(c[1]), static_cast<unsigned char>(c[2])};
}

namespace {

// A series' error bar at point i: its half-length, or 0 where it gives none (or no finite one).
double err_at(const Series& s, size_t i) {
  return i < s.err.size() && std::isfinite(s.err[i]) ? std::fabs(s.err[i]) : 0.0;
}

// One line plot with its top-left corner at (ox, oy): axes kLineAxesWidth x kLineAxesHeight,
// the legend to their right.
void draw_panel(cv::Mat& img, int ox, int oy, const Panel& p) {
  const auto& series = p.series;
  Axes a{{ox + kLineAxesLeft, oy + 50, kLineAxesWidth, kLineAxesHeight}, 1e9, -1e9, 1e9, -1e9};
  for (const auto& s : series)
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      a.x0 = std::min(a.x0, s.x[i]);
      a.x1 = std::max(a.x1, s.x[i]);
      const double e = err_at(s, i);
      a.y0 = std::min(a.y0, s.y[i] - e);
      a.y1 = std::max(a.y1, s.y[i] + e);
    }
  if (a.x0 > a.x1) a.x0 = a.x1 = 0;  // no finite point at all
  if (a.y0 > a.y1) a.y0 = a.y1 = 0;
  if (a.x0 >= a.x1) a.x1 = a.x0 + 1;
  if (a.y0 >= a.y1) a.y1 = a.y0 + 1e-3;
  a.y0 = std::min(a.y0, 0.0);
  // A twentieth of each span to spare, so that no bar's cap or marker lies on the frame; markers
  // stand at the first and last x (a preference's ends), so their panels get it along x as well.
  a.pad_y = (a.y1 - a.y0) / 20;
  a.pad_x = p.markers ? (a.x1 - a.x0) / 20 : 0.0;
  a.y0 -= a.pad_y;
  a.y1 += a.pad_y;
  a.x0 -= a.pad_x;
  a.x1 += a.pad_x;
  draw_axes(img, a, p.xlabel, p.ylabel, p.title);
  for (size_t k = 0; k < series.size(); ++k) {
    const auto& s = series[k];
    const cv::Scalar& col = kLine[k % kLineColours];
    const bool square = (k / kLineColours) % 2 == 1;
    auto mark = [&](cv::Point pt) {
      if (square)
        cv::rectangle(img, pt - cv::Point(4, 4), pt + cv::Point(4, 4), col, -1, cv::LINE_AA);
      else
        cv::circle(img, pt, 4, col, -1, cv::LINE_AA);
    };
    for (size_t i = 1; i < s.x.size(); ++i) cv::line(img, a.map(s.x[i - 1], s.y[i - 1]), a.map(s.x[i], s.y[i]), col, 2, cv::LINE_AA);
    for (size_t i = 0; i < s.x.size(); ++i) {  // error bars, with caps
      const double e = err_at(s, i);
      if (e == 0) continue;
      const cv::Point lo = a.map(s.x[i], s.y[i] - e), hi = a.map(s.x[i], s.y[i] + e);
      cv::line(img, lo, hi, col, 1);
      cv::line(img, lo - cv::Point(3, 0), lo + cv::Point(3, 0), col, 1);
      cv::line(img, hi - cv::Point(3, 0), hi + cv::Point(3, 0), col, 1);
    }
    if (p.markers)
      for (size_t i = 0; i < s.x.size(); ++i) mark(a.map(s.x[i], s.y[i]));
    // the legend, right of the axes: a swatch and the name, cut to what fits
    const int ly = a.r.y + 8 + 16 * static_cast<int>(k), lx = a.r.x + a.r.width + 12;
    if (ly > oy + kPanelH - 8) continue;  // more series than lines of legend: the rest go unnamed
    cv::line(img, {lx, ly - 4}, {lx + 16, ly - 4}, col, 2, cv::LINE_AA);
    mark({lx + 8, ly - 4});
    std::string name = s.name.size() > 30 ? s.name.substr(0, 29) + "~" : s.name;
    cv::putText(img, name, {lx + 22, ly}, cv::FONT_HERSHEY_SIMPLEX, 0.4, col, 1, cv::LINE_AA);
  }
}

}  // namespace

void write_panels_png(const std::vector<Panel>& panels, const std::string& path) {
  const int n = std::max<int>(1, static_cast<int>(panels.size()));
  cv::Mat img(n * kPanelH, kPanelW + kLegendW, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t i = 0; i < panels.size(); ++i) draw_panel(img, 0, static_cast<int>(i) * kPanelH, panels[i]);
  save(img, path);
}

void write_lines_png(const std::vector<Series>& series, const std::string& title, const std::string& ylabel,
                     const std::string& path, const std::string& xlabel, bool markers) {
  write_panels_png({Panel{title, ylabel, xlabel, series, markers}}, path);
}

}  // namespace sieve::image
