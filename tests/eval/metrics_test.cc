// The hypervolume test vectors TV1-TV7 and the other metric vectors of the reference
// (shared/reference/algorithms.md A3), checked against WFG, the 2-D sweep and the
// inclusion-exclusion oracle; Wilson intervals against known values.
#include "eval/metrics.h"

#include <gtest/gtest.h>

#include <random>

namespace sieve::eval {
namespace {

struct Tv {
  const char* id;
  Point ref;
  std::vector<Point> pts;
  double hv;
};

TEST(Hypervolume, ReferenceTestVectors) {
  const Tv tvs[] = {
      {"TV1", {0, 0}, {{1, 3}, {2, 2}, {3, 1}}, 6},
      {"TV2", {0, 0}, {{4, 1}, {2, 3}, {1, 1}, {-1, 5}, {2, 3}}, 8},
      {"TV3", {0, 0, 0}, {{2, 1, 1}, {1, 2, 1}, {1, 1, 2}}, 4},
      {"TV4", {0, 0, 0}, {{1, 2, 3}, {2, 3, 1}, {3, 1, 2}}, 13},
      {"TV5", {-1, -1}, {{0.5, 2}, {1.5, 0.5}}, 6},
      {"TV6", {0, 0, 0, 0}, {{2, 1, 1, 1}, {1, 2, 1, 1}, {1, 1, 2, 1}, {1, 1, 1, 2}}, 5},
      {"TV7", {-1, -2, 0}, {{1, 1, 1}, {0, 3, 2}, {2, -1, 3}, {0.5, 0.5, 0.5}}, 19},
  };
  for (const auto& t : tvs) {
    EXPECT_NEAR(hypervolume(t.ref, t.pts), t.hv, 1e-12) << t.id;
    EXPECT_NEAR(hypervolume_inclusion_exclusion(t.ref, t.pts), t.hv, 1e-12) << t.id;
  }
  // TVmin (native minimisation (1,1) ref) equals maximisation of the negated points.
  EXPECT_NEAR(hypervolume({-1, -1}, {{-0.2, -0.8}, {-0.5, -0.5}, {-0.8, -0.2}}), 0.37, 1e-12);
}

TEST(Hypervolume, RandomFrontsAgreeWithOracle) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0, 1);
  for (int trial = 0; trial < 40; ++trial) {
    int d = 2 + trial % 3, n = 1 + trial % 9;
    std::vector<Point> pts(n, Point(d));
    for (auto& p : pts)
      for (auto& x : p) x = u(rng);
    Point ref(d, 0.05);
    EXPECT_NEAR(hypervolume(ref, pts), hypervolume_inclusion_exclusion(ref, pts), 1e-10);
  }
  EXPECT_THROW(hypervolume({0, 0}, {{1, 2, 3}}), std::invalid_argument);
  EXPECT_EQ(hypervolume({0, 0}, {}), 0.0);
}

TEST(Metrics, ParetoFilterDropsDominatedAndDuplicates) {
  auto f = pareto_filter({{4, 1}, {2, 3}, {1, 1}, {2, 3}, {-1, 5}});
  EXPECT_EQ(f, (std::vector<Point>{{4, 1}, {2, 3}, {-1, 5}}));
  EXPECT_TRUE(dominates({2, 2}, {2, 1}));
  EXPECT_FALSE(dominates({2, 2}, {2, 2}));
}

TEST(Metrics, ExpectedUtilityAndSparsity) {
  std::vector<Point> front = {{1, 3}, {2, 2}, {3, 1}};
  std::vector<Point> w = {{1, 0}, {0.5, 0.5}, {0, 1}};
  EXPECT_NEAR(expected_utility(front, w), 8.0 / 3.0, 1e-12);
  EXPECT_NEAR(sparsity(front), 2.0, 1e-12);
  EXPECT_EQ(sparsity({{1, 1}}), 0.0);
}

TEST(Metrics, EquallySpacedWeights) {
  auto w = equally_spaced_weights(2, 5);
  ASSERT_EQ(w.size(), 5u);
  EXPECT_EQ(w[0], (Point{1, 0}));
  EXPECT_EQ(w[2], (Point{0.5, 0.5}));
  EXPECT_EQ(w[4], (Point{0, 1}));
  auto w3 = equally_spaced_weights(3, 10);
  EXPECT_GE(w3.size(), 10u);
  for (auto& p : w3) EXPECT_NEAR(p[0] + p[1] + p[2], 1.0, 1e-12);
}

TEST(Metrics, Wilson) {
  auto [lo, hi] = wilson95(45, 50);
  EXPECT_NEAR(lo, 0.7864, 1e-3);
  EXPECT_NEAR(hi, 0.9565, 1e-3);
  auto all = wilson95(50, 50);
  EXPECT_NEAR(all.first, 0.9287, 1e-3);
  EXPECT_DOUBLE_EQ(all.second, 1.0);
  EXPECT_EQ(wilson95(0, 0), (std::pair<double, double>{0.0, 1.0}));
}

}  // namespace
}  // namespace sieve::eval
