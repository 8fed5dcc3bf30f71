// The GPI-LS / OLS outer loop over two objectives: corners of the CCS's upper envelope, the
// optimistic priority, CCS maintenance and the next training weights, on hand-worked cases.
#include "learn/linear_support.h"

#include <gtest/gtest.h>

#include <cmath>

namespace sieve::learn {
namespace {

void expect_weights(const std::vector<Vec2>& got, const std::vector<double>& us) {
  ASSERT_EQ(got.size(), us.size());
  for (size_t i = 0; i < us.size(); ++i) {
    EXPECT_NEAR(got[i][0], us[i], 1e-12) << i;
    EXPECT_NEAR(got[i][1], 1 - us[i], 1e-12) << i;
  }
}

TEST(LinearSupport, StartsFromTheExtrema) {
  LinearSupport ls;
  expect_weights(ls.corner_weights(), {0, 1});
  EXPECT_TRUE(std::isinf(ls.priority({0.5, 0.5})));
  EXPECT_EQ(ls.next_weights().size(), 2u);
  // One extremum visited: the other is still unbounded, the visited one is known.
  EXPECT_TRUE(ls.add_solution({10, 0}, {1, 0}));
  EXPECT_TRUE(std::isinf(ls.priority({0, 1})));
  EXPECT_EQ(ls.priority({1, 0}), 0.0);
  auto m = ls.next_weights();
  ASSERT_EQ(m.size(), 2u);
  EXPECT_EQ(m[0], (Vec2{1, 0}));  // the support first
  EXPECT_EQ(m[1], (Vec2{0, 1}));
}

TEST(LinearSupport, CornersAndOptimisticPriorities) {
  LinearSupport ls;
  ls.add_solution({10, 0}, {1, 0});
  ls.add_solution({0, 10}, {0, 1});
  // 10u and 10 - 10u cross at u = 0.5; the best any policy could do there without beating
  // the extrema is (10, 10), worth 10 against the CCS's 5.
  expect_weights(ls.corner_weights(), {0, 0.5, 1});
  EXPECT_NEAR(ls.priority({0.5, 0.5}), 5.0, 1e-12);
  EXPECT_TRUE(ls.add_solution({6, 6}, {0.5, 0.5}));
  ASSERT_EQ(ls.ccs().size(), 3u);
  // Envelope max(10u, 10 - 10u, 6): corners at u = 0.4 and 0.6; 0.5 no longer is one.
  expect_weights(ls.corner_weights(), {0, 0.4, 0.6, 1});
  // At u = 0.4 the constraints v0 <= 10, v1 <= 10, v0 + v1 <= 12 allow (2, 10): 6.8 vs 6.
  EXPECT_NEAR(ls.priority({0.4, 0.6}), 0.8, 1e-12);
  EXPECT_NEAR(ls.priority({0.6, 0.4}), 0.8, 1e-12);
  EXPECT_EQ(ls.priority({0.5, 0.5}), 0.0);
  auto m = ls.next_weights();
  ASSERT_EQ(m.size(), 5u);  // three support weights and the two corners of priority 0.8
  EXPECT_NEAR(m[3][0], 0.4, 1e-12);
  EXPECT_NEAR(m[4][0], 0.6, 1e-12);
  EXPECT_EQ(ls.next_weights(1).size(), 4u);
}

TEST(LinearSupport, DropsDominatedAndObsoleteValues) {
  LinearSupport ls;
  ls.add_solution({10, 0}, {1, 0});
  ls.add_solution({0, 10}, {0, 1});
  EXPECT_FALSE(ls.add_solution({3, 3}, {0.5, 0.5}));   // 3 < 5 at the only new weight
  EXPECT_FALSE(ls.add_solution({10, 0}, {0.3, 0.7}));  // already in the CCS
  EXPECT_EQ(ls.ccs().size(), 2u);
  EXPECT_EQ(ls.visited().size(), 4u);
  // Better than both extrema at every visited weight: the only member left.
  EXPECT_TRUE(ls.add_solution({11, 11}, {0.5, 0.5}));
  ASSERT_EQ(ls.ccs().size(), 1u);
  EXPECT_EQ(ls.ccs()[0], (Vec2{11, 11}));
  EXPECT_EQ(ls.support()[0], (Vec2{0.5, 0.5}));
  EXPECT_EQ(ls.max_value({1, 0}), 11.0);
}

TEST(LinearSupport, JsonRoundTripAndBadInput) {
  LinearSupport ls;
  ls.add_solution({10, 0}, {1, 0});
  ls.add_solution({-2, 7}, {0, 1});
  auto back = LinearSupport::from_json(nlohmann::json::parse(ls.to_json().dump()));
  EXPECT_EQ(back.ccs(), ls.ccs());
  EXPECT_EQ(back.support(), ls.support());
  EXPECT_EQ(back.visited(), ls.visited());
  EXPECT_THROW(ls.add_solution({1, 1}, {0.7, 0.7}), std::invalid_argument);
  EXPECT_THROW(ls.add_solution({NAN, 1}, {0.5, 0.5}), std::invalid_argument);
  EXPECT_THROW(LinearSupport::from_json({{"ccs", 3}}), std::invalid_argument);
}

}  // namespace
}  // namespace sieve::learn
