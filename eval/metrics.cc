// Wilson intervals, Pareto filtering, hypervolume, expected utility and sparsity. See metrics.h.
#include "eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <stdexcept>

namespace sieve::eval {

std::pair<double, double> wilson95(int s, int n) {
  if (n <= 0) return {0.0, 1.0};
  const double z = 1.959963984540054;
  double p = static_cast<double>(s) / n, z2 = z * z;
  double denom = 1 + z2 / n;
  double centre = (p + z2 / (2 * n)) / denom;
  double half = z * std::sqrt(p * (1 - p) / n + z2 / (4.0 * n * n)) / denom;
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

bool dominates(const Point& a, const Point& b) {
  bool strictly = false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i] < b[i]) return false;
    if (a[i] > b[i]) strictly = true;
  }
  return strictly;
}

std::vector<Point> pareto_filter(const std::vector<Point>& pts) {
  std::vector<Point> out;
  for (size_t i = 0; i < pts.size(); ++i) {
    bool keep = true;
    for (size_t j = 0; j < pts.size() && keep; ++j) {
      if (i == j) continue;
      if (dominates(pts[j], pts[i])) keep = false;
      if (j < i && pts[j] == pts[i]) keep = false;  // duplicate: keep the first
    }
    if (keep) out.push_back(pts[i]);
  }
  return out;
}

namespace {

void check_dims(const Point& ref, const std::vector<Point>& pts) {
  if (ref.empty()) throw std::invalid_argument("hypervolume: empty reference point");
  for (const auto& p : pts)
    if (p.size() != ref.size())
      throw std::invalid_argument("hypervolume: point of dimension " + std::to_string(p.size()) +
                                  " vs reference of dimension " + std::to_string(ref.size()));
}

std::vector<Point> beating(const Point& ref, const std::vector<Point>& pts) {
  std::vector<Point> out;
  for (const auto& p : pts) {
    bool ok = true;
    for (size_t j = 0; j < ref.size(); ++j) ok = ok && p[j] > ref[j];
    if (ok) out.push_back(p);
  }
  return out;
}

double hv2d(const Point& ref, std::vector<Point> pts) {
  std::sort(pts.begin(), pts.end(), [](const Point& a, const Point& b) { return a[0] > b[0]; });
  double hv = 0, y_prev = ref[1];
  for (const auto& p : pts)
    if (p[1] > y_prev) {
      hv += (p[0] - ref[0]) * (p[1] - y_prev);
      y_prev = p[1];
    }
  return hv;
}

double inclhv(const Point& ref, const Point& p) {
  double v = 1;
  for (size_t j = 0; j < ref.size(); ++j) v *= p[j] - ref[j];
  return v;
}

// WFG on points that all beat ref (While, Bradstreet & Barone 2012).
double wfg(const Point& ref, std::vector<Point> pts) {
  if (pts.empty()) return 0;
  if (ref.size() == 2) return hv2d(ref, pts);
  if (pts.size() == 1) return inclhv(ref, pts[0]);
  const size_t d = ref.size();
  std::sort(pts.begin(), pts.end(), [d](const Point& a, const Point& b) { return a[d - 1] > b[d - 1]; });
  double hv = 0;
  for (size_t k = 0; k < pts.size(); ++k) {
    std::vector<Point> limited;
    for (size_t i = k + 1; i < pts.size(); ++i) {
      Point q(d);
      for (size_t j = 0; j < d; ++j) q[j] = std::min(pts[i][j], pts[k][j]);
      limited.push_back(std::move(q));
    }
    hv += inclhv(ref, pts[k]) - wfg(ref, pareto_filter(limited));
  }
  return hv;
}

}  // namespace

double hypervolume(const Point& ref, const std::vector<Point>& points) {
  check_dims(ref, points);
  auto pts = pareto_filter(beating(ref, points));
  return wfg(ref, pts);
}

double hypervolume_inclusion_exclusion(const Point& ref, const std::vector<Point>& points) {
  check_dims(ref, points);
  auto pts = beating(ref, points);
  if (pts.size() > 20) throw std::invalid_argument("inclusion-exclusion is limited to 20 points");
  double hv = 0;
  const size_t n = pts.size(), d = ref.size();
  for (uint32_t mask = 1; mask < (1u << n); ++mask) {
    double v = 1;
    for (size_t j = 0; j < d; ++j) {
      double m = INFINITY;
      for (size_t i = 0; i < n; ++i)
        if (mask & (1u << i)) m = std::min(m, pts[i][j]);
      v *= m - ref[j];
    }
    hv += (__builtin_popcount(mask) % 2 ? 1.0 : -1.0) * v;
  }
  return hv;
}

double expected_utility(const std::vector<Point>& front, const std::vector<Point>& weights) {
  if (front.empty() || weights.empty()) throw std::invalid_argument("expected_utility: empty input");
  double sum = 0;
  for (const auto& w : weights) {
    double best = -INFINITY;
    for (const auto& v : front)
      best = std::max(best, std::inner_product(w.begin(), w.end(), v.begin(), 0.0));
    sum += best;
  }
  return sum / weights.size();
}

double sparsity(const std::vector<Point>& front) {
  if (front.size() < 2) return 0;
  double s = 0;
  for (size_t j = 0; j < front[0].size(); ++j) {
    std::vector<double> v;
    for (const auto& p : front) v.push_back(p[j]);
    std::sort(v.begin(), v.end());
    for (size_t i = 0; i + 1 < v.size(); ++i) s += (v[i + 1] - v[i]) * (v[i + 1] - v[i]);
  }
  return s / (front.size() - 1);
}

std::vector<Point> equally_spaced_weights(int dim, int n) {
  if (dim < 1 || n < 1) throw std::invalid_argument("equally_spaced_weights: dim and n must be >= 1");
  std::vector<Point> out;
  if (dim == 1) return {Point{1.0}};
  if (dim == 2) {
    for (int i = 0; i < n; ++i) {
      double a = n == 1 ? 0.5 : 1.0 - static_cast<double>(i) / (n - 1);
      out.push_back({a, 1.0 - a});
    }
    return out;
  }
  // Das-Dennis: all compositions of H into dim parts, for the smallest H giving >= n points.
  auto count = [dim](int h) {
    double c = 1;  // C(h + dim - 1, dim - 1)
    for (int i = 1; i < dim; ++i) c = c * (h + i) / i;
    return c;
  };
  int h = 1;
  while (count(h) < n) ++h;
  Point cur(dim);
  std::function<void(int, int)> rec = [&](int j, int left) {
    if (j == dim - 1) {
      cur[j] = static_cast<double>(left) / h;
      out.push_back(cur);
      return;
    }
    for (int i = left; i >= 0; --i) {
      cur[j] = static_cast<double>(i) / h;
      rec(j + 1, left - i);
    }
  };
  rec(0, h);
  return out;
}

}  // namespace sieve::eval
