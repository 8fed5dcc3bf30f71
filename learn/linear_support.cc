// Optimistic linear support over two objectives (GPI-LS's preferences). See linear_support.h.
#include "learn/linear_support.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace sieve::learn {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

double dot(const Vec2& a, const Vec2& b) { return a[0] * b[0] + a[1] * b[1]; }

// Tolerance relative to the size of the numbers compared.
bool near(double a, double b, double scale) { return std::fabs(a - b) <= 1e-9 * std::max(1.0, scale); }

bool same(const Vec2& a, const Vec2& b) {
  double s = std::max({std::fabs(a[0]), std::fabs(a[1]), std::fabs(b[0]), std::fabs(b[1])});
  return near(a[0], b[0], s) && near(a[1], b[1], s);
}

Vec2 weight(double u) { return {u, 1.0 - u}; }

}  // namespace

double LinearSupport::max_value(const Vec2& w) const {
  double best = -kInf;
  for (const auto& v : ccs_) best = std::max(best, dot(w, v));
  return best;
}

bool LinearSupport::add_solution(const Vec2& v, const Vec2& w) {
  if (!(std::isfinite(v[0]) && std::isfinite(v[1]) && w[0] >= 0 && w[1] >= 0 && near(w[0] + w[1], 1.0, 1.0)))
    throw std::invalid_argument("linear support: need a finite value and a weight (u, 1-u), u in [0, 1]");
  if (std::none_of(visited_.begin(), visited_.end(), [&](const Vec2& x) { return same(x, w); })) visited_.push_back(w);
  for (const auto& c : ccs_)
    if (same(c, v)) return false;
  // Candidates: the CCS, then v. At each visited weight the best candidate survives; ties go to
  // the earlier one, so v joins only where it is strictly better than every member.
  std::vector<Vec2> cand = ccs_, cand_w = support_;
  cand.push_back(v);
  cand_w.push_back(w);
  std::vector<bool> keep(cand.size(), false);
  for (const auto& x : visited_) {
    size_t best = 0;
    for (size_t i = 1; i < cand.size(); ++i) {
      double a = dot(x, cand[i]), b = dot(x, cand[best]);
      if (a > b && !near(a, b, std::max(std::fabs(a), std::fabs(b)))) best = i;
    }
    keep[best] = true;
  }
  ccs_.clear();
  support_.clear();
  for (size_t i = 0; i < cand.size(); ++i)
    if (keep[i]) {
      ccs_.push_back(cand[i]);
      support_.push_back(cand_w[i]);
    }
  return keep.back();
}

std::vector<Vec2> LinearSupport::corner_weights() const {
  std::vector<double> us = {0.0, 1.0};
  for (size_t i = 0; i < ccs_.size(); ++i)
    for (size_t j = i + 1; j < ccs_.size(); ++j) {
      // f_i(u) = v_i1 + u (v_i0 - v_i1); the two lines cross where f_i = f_j.
      double si = ccs_[i][0] - ccs_[i][1], sj = ccs_[j][0] - ccs_[j][1];
      if (si == sj) continue;
      double u = (ccs_[j][1] - ccs_[i][1]) / (si - sj);
      if (!(u > 0.0 && u < 1.0)) continue;
      double m = max_value(weight(u)), fi = dot(weight(u), ccs_[i]);
      if (near(fi, m, std::fabs(m))) us.push_back(u);  // both lines are on the envelope there
    }
  std::sort(us.begin(), us.end());
  std::vector<Vec2> out;
  for (double u : us)
    if (out.empty() || !near(out.back()[0], u, 1.0)) out.push_back(weight(u));
  return out;
}

double LinearSupport::priority(const Vec2& c) const {
  if (visited_.empty() || ccs_.empty()) return kInf;
  double lo = 1, hi = 0;
  for (const auto& x : visited_) {
    lo = std::min(lo, x[0]);
    hi = std::max(hi, x[0]);
    if (near(x[0], c[0], 1.0)) return 0.0;  // c . v <= max_CCS c . v is itself a constraint
  }
  // Constraints x . v <= max_CCS x . v for visited x bound c . v only if c lies between them.
  if (c[0] < lo || c[0] > hi) return kInf;
  const double base = max_value(c);
  double best = -kInf;
  for (size_t i = 0; i < visited_.size(); ++i)
    for (size_t j = i + 1; j < visited_.size(); ++j) {
      const Vec2 &a = visited_[i], &b = visited_[j];
      double det = a[0] * b[1] - a[1] * b[0];
      if (std::fabs(det) < 1e-12) continue;
      double ra = max_value(a), rb = max_value(b);
      Vec2 v = {(ra * b[1] - rb * a[1]) / det, (a[0] * rb - b[0] * ra) / det};  // a.v = ra, b.v = rb
      bool feasible = true;
      for (const auto& x : visited_) {
        double lhs = dot(x, v), rhs = max_value(x);
        if (lhs > rhs && !near(lhs, rhs, std::max(std::fabs(lhs), std::fabs(rhs)))) {
          feasible = false;
          break;
        }
      }
      if (feasible) best = std::max(best, dot(c, v));
    }
  if (best == -kInf) return 0.0;
  double p = best - base;
  return p > 1e-9 * std::max(1.0, std::fabs(base)) ? p : 0.0;
}

std::vector<Vec2> LinearSupport::next_weights(int top_k) const {
  std::vector<Vec2> m;
  auto add = [&](const Vec2& w) {
    if (std::none_of(m.begin(), m.end(), [&](const Vec2& x) { return same(x, w); })) m.push_back(w);
  };
  for (const auto& w : support_) add(w);
  std::vector<std::pair<double, Vec2>> ranked;
  for (const auto& c : corner_weights()) ranked.push_back({priority(c), c});
  std::stable_sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  int taken = 0;
  for (const auto& [p, c] : ranked) {
    if (taken >= top_k || p <= 0) break;
    add(c);
    ++taken;
  }
  add({1, 0});  // the extrema always stay: one conditioned head serves every weight
  add({0, 1});
  return m;
}

nlohmann::json LinearSupport::to_json() const {
  return {{"ccs", ccs_}, {"support", support_}, {"visited", visited_}};
}

LinearSupport LinearSupport::from_json(const nlohmann::json& j) {
  LinearSupport ls;
  try {
    ls.ccs_ = j.at("ccs").get<std::vector<Vec2>>();
    ls.support_ = j.at("support").get<std::vector<Vec2>>();
    ls.visited_ = j.at("visited").get<std::vector<Vec2>>();
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("linear support: ") + e.what());
  }
  if (ls.ccs_.size() != ls.support_.size()) throw std::invalid_argument("linear support: ccs and support differ in length");
  return ls;
}

}  // namespace sieve::learn
