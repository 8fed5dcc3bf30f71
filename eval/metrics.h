// Evaluation metrics of the papers: Wilson intervals for success rates, and the
// multi-objective indicators of morl-baselines (maximisation throughout): Pareto filtering,
// exact hypervolume (2-D sweep; WFG for more objectives; inclusion-exclusion as a test
// oracle), expected utility, sparsity, and equally spaced weights. Pure functions; thread-safe.
#pragma once
#include <utility>
#include <vector>

namespace sieve::eval {

using Point = std::vector<double>;

// 95% Wilson score interval of s successes in n trials: {lo, hi}; {0, 1} when n == 0.
std::pair<double, double> wilson95(int successes, int n);

// a dominates b: a >= b in every objective and a > b in at least one.
bool dominates(const Point& a, const Point& b);

// Drops dominated points and duplicates; keeps the input order of the rest.
std::vector<Point> pareto_filter(const std::vector<Point>& points);

// Exact hypervolume dominated by `points` above reference point `ref` (maximisation).
// Points that do not strictly beat ref in every objective are ignored; no normalisation.
// 2-D uses the sweep, d >= 3 uses WFG. Throws std::invalid_argument on mismatched sizes.
double hypervolume(const Point& ref, const std::vector<Point>& points);
// Inclusion-exclusion (exponential in |points|): only for tests, |points| <= 20.
double hypervolume_inclusion_exclusion(const Point& ref, const std::vector<Point>& points);

// Expected utility: mean over weights of the best w·v over the front.
double expected_utility(const std::vector<Point>& front, const std::vector<Point>& weights);

// PGMORL sparsity: sum over objectives of squared gaps of the sorted values / (|F| - 1).
double sparsity(const std::vector<Point>& front);

// n equally spaced weights on the simplex: linspace for 2 objectives ((1,0) ... (0,1)),
// Das-Dennis lattice points for more (the smallest lattice with at least n points).
// morl-baselines uses pymoo's Riesz-energy directions, which are not reproducible in C++.
std::vector<Point> equally_spaced_weights(int dim, int n);

}  // namespace sieve::eval
