// Optimistic linear support over two objectives: the outer loop GPI-LS uses to choose the
// preferences it trains on (reference A1b, steps 1-7). It keeps a partial convex coverage set
// (CCS) of value vectors measured at visited weights, finds the corner weights of the CCS's
// upper envelope, and ranks them by how much a better policy could still gain there.
//
// Weights are w = (u, 1 - u), u in [0, 1]; a value vector v scalarises to w . v.
//
// Priority of a corner c. GPI-LS uses max_{v in G} c . v - max_{v in CCS} c . v, where G is the
// GPI policy's value evaluated at every corner. That needs extra evaluation episodes at every
// corner; with a few episodes per iteration on two cores we use the OLS priority instead (A1b
// step 7): the largest c . v any value vector could reach without beating the CCS at a visited
// weight (a 2-D linear programme), minus max_CCS c . v. Both are zero where the CCS is known to
// be optimal, and the extrema start at priority infinity.
#pragma once
#include <array>
#include <nlohmann/json.hpp>
#include <vector>

namespace sieve::learn {

using Vec2 = std::array<double, 2>;

class LinearSupport {
 public:
  // Records the value v measured with weight w. v joins the CCS unless it is no better than the
  // CCS at every visited weight (w included); CCS members that are no longer best at any visited
  // weight are dropped. Returns whether v joined.
  bool add_solution(const Vec2& v, const Vec2& w);

  const std::vector<Vec2>& ccs() const { return ccs_; }
  const std::vector<Vec2>& visited() const { return visited_; }
  // The weights the current CCS members were found at (GPI-LS's weight support).
  const std::vector<Vec2>& support() const { return support_; }
  // max_{v in CCS} w . v; -infinity when the CCS is empty.
  double max_value(const Vec2& w) const;

  // Corner weights of the CCS's upper envelope, the two extrema included, sorted by u.
  std::vector<Vec2> corner_weights() const;
  // OLS priority of weight c (see above): +infinity while some direction is unbounded, i.e.
  // before both extrema were visited.
  double priority(const Vec2& c) const;
  // The next training set M = support ∪ the top_k corners by priority (the best first) ∪ the two
  // extrema. Corners of priority 0 are left out; duplicates are merged. GPI-LS drops an
  // extremum once the CCS is optimal there; one conditioned head must keep serving both ends.
  std::vector<Vec2> next_weights(int top_k = 4) const;

  nlohmann::json to_json() const;
  static LinearSupport from_json(const nlohmann::json& j);

 private:
  std::vector<Vec2> ccs_, support_, visited_;
};

}  // namespace sieve::learn
