// The report's side-by-side comparisons, from hand-made evaluation reports and GRPO metrics
// in a reproduce-shaped folder: pooled rates, the differences in points, KL over the
// iterations that updated, monotone returns over the words, and tables left out when only
// one of their rows exists.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "common/files.h"
#include "image/plot.h"
#include "learn/report.h"

namespace sieve::learn {
namespace {

std::string cell(const std::string& task, const std::string& perturbation, double keep, int successes, int episodes,
                 const std::string& word = "balanced", double w_eff = 0.5, double eff = 0, double safe = 0) {
  return R"({"task": ")" + task + R"(", "suite": "mw8", "perturbation": ")" + perturbation +
         R"(", "keep_ratio": )" + std::to_string(keep) + R"(, "successes": )" + std::to_string(successes) +
         R"(, "episodes": )" + std::to_string(episodes) + R"(, "preference": {"label": ")" + word +
         R"(", "weights": [)" + std::to_string(w_eff) + ", " + std::to_string(1 - w_eff) +
         R"(]}, "returns": {"efficiency": )" + std::to_string(eff) + R"(, "safety": )" + std::to_string(safe) + "}}";
}

void write_report(const std::string& dir, const std::string& name, const std::vector<std::string>& cells,
                  const std::string& extra = "") {
  std::string j = R"({"cells": [)";
  for (size_t i = 0; i < cells.size(); ++i) j += (i ? "," : "") + cells[i];
  j += "]" + extra + "}";
  write_file_atomic(dir + "/tables/" + name + ".json", j);
}

std::string fresh_dir(const std::string& name) {
  std::string d = ::testing::TempDir() + "/" + name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d + "/tables");
  return d;
}

TEST(Report, RobustnessPoolsPerturbationsAndGivesThePointDifference) {
  const std::string d = fresh_dir("report_robust");
  EXPECT_EQ(comparison_markdown(d), "");
  // pruning-aware: clean 9/10 + 10/10, perturbed (light 6/10, layout 8/10) = 14/20 = 70 %
  write_report(d, "robust_pruned",
               {cell("a", "none", 0.5, 9, 10), cell("b", "none", 0.5, 10, 10), cell("a", "light:3", 0.5, 6, 10),
                cell("a", "layout:3", 0.5, 8, 10)});
  // alone, a comparison has no table
  EXPECT_EQ(comparison_markdown(d), "");
  // full-token: clean 19/20 = 95 %, perturbed 13/20 = 65 %
  write_report(d, "robust_rl_full_tokens",
               {cell("a", "none", 1.0, 10, 10), cell("b", "none", 1.0, 9, 10), cell("a", "light:3", 1.0, 5, 10),
                cell("a", "layout:3", 1.0, 8, 10)});
  const std::string md = comparison_markdown(d);
  EXPECT_NE(md.find("PARL-VLA Table 1"), std::string::npos) << md;
  EXPECT_NE(md.find("| pruning-aware GRPO (replay) | 0.50 | 95.0 | 60.0 | 80.0 | 70.0 (14/20) |"), std::string::npos)
      << md;
  EXPECT_NE(md.find("| full-token GRPO (fixed ρ = 1.0) | 1.00 | 95.0 | 50.0 | 80.0 | 65.0 (13/20) |"), std::string::npos)
      << md;
  EXPECT_NE(md.find("+5.0 points under perturbation, +0.0 without"), std::string::npos) << md;
  EXPECT_EQ(md.find("Table 3"), std::string::npos);  // no budget reports
  // a report that exists but is not one is an error naming it, not a silent gap
  write_file_atomic(d + "/tables/robust_full_tokens.json", R"({"cells": [{"task": "a", "episodes": 10}]})");
  EXPECT_THROW(comparison_markdown(d), std::runtime_error);  // a cell without successes
  std::filesystem::remove(d + "/tables/robust_full_tokens.json");
  write_file_atomic(d + "/tables/robust_fastv.json", "{\"cells\": [");
  try {
    comparison_markdown(d);
    FAIL() << "an unreadable report was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("robust_fastv.json"), std::string::npos) << e.what();
  }
}

TEST(Report, BudgetsGiveMeanAndWorstOverKeepRatios) {
  const std::string d = fresh_dir("report_budget");
  write_report(d, "spectrum_replay",
               {cell("a", "none", 0.3, 8, 10), cell("a", "none", 0.4, 9, 10), cell("a", "none", 0.5, 10, 10)});
  write_report(d, "fixed_0.3",
               {cell("a", "none", 0.3, 9, 10), cell("a", "none", 0.4, 6, 10), cell("a", "none", 0.5, 6, 10)});
  const std::string md = comparison_markdown(d);
  EXPECT_NE(md.find("| GRPO, keep-ratio curriculum | 80.0 | 90.0 | 100.0 | 90.0 | 80.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| GRPO, fixed ρ = 0.3 | 90.0 | 60.0 | 60.0 | 70.0 | 60.0 |"), std::string::npos) << md;
}

TEST(Report, UpdatesAverageKlOverIterationsThatUpdated) {
  const std::string d = fresh_dir("report_updates");
  for (auto [run, kl] : {std::pair<std::string, double>{"grpo_replay", 0.01}, {"grpo_mismatch", 0.3}}) {
    std::filesystem::create_directories(d + "/runs/" + run);
    // the first iteration kept no group (samples 0): it must not pull the mean KL down
    write_file_atomic(d + "/runs/" + run + "/metrics.jsonl",
                      R"({"approx_kl": 0, "samples": 0, "rollout_success": 0.5})" "\n"
                      R"({"approx_kl": )" + std::to_string(kl) + R"(, "approx_kl_max": )" + std::to_string(2 * kl) +
                          R"(, "clip_fraction": 0.1, "samples": 64, "rollout_success": 0.7})" "\n"
                          R"({"approx_kl": )" + std::to_string(kl) + R"(, "clip_fraction": 0.3, "samples": 64, "rollout_success": 0.9})" "\n");
  }
  write_report(d, "spectrum_replay", {cell("a", "none", 0.3, 1, 10), cell("a", "none", 0.5, 7, 10)});
  const std::string md = comparison_markdown(d);
  EXPECT_NE(md.find("| replayed pruning (k, noise seed) | 3 (2) | 0.0100 | 0.0200 | 0.200 | 70.0 | 70.0 (7/10) |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| updates with another budget | 3 (2) | 0.3000 | 0.6000 | 0.200 | 70.0 | – |"), std::string::npos)
      << md;
  // without Table 3's evaluation the replay row reads Table 1's clean cells at keep 0.5
  std::filesystem::remove(d + "/tables/spectrum_replay.json");
  write_report(d, "robust_pruned", {cell("a", "none", 0.5, 6, 10), cell("a", "light:3", 0.5, 1, 10)});
  const std::string md2 = comparison_markdown(d);
  EXPECT_NE(md2.find("| replayed pruning (k, noise seed) | 3 (2) | 0.0100 | 0.0200 | 0.200 | 70.0 | 60.0 (6/10) |"),
            std::string::npos)
      << md2;
}

TEST(Report, PreferencesCountMonotoneReturnsAndListTheWords) {
  const std::string d = fresh_dir("report_pref");
  // the shipped policy alone: its words, no comparison
  write_report(d, "preference_shipped", {cell("a", "none", 0.5, 9, 10, "rapidly", 0.9, 4, -2),
                                         cell("a", "none", 0.5, 10, 10, "precisely", 0.1, 1, -1)});
  const std::string alone = comparison_markdown(d);
  EXPECT_NE(alone.find("Steering by words"), std::string::npos) << alone;
  EXPECT_NE(alone.find("| precisely | (0.10, 0.90) | 100.0 (10/10) | 1.00 | -1.00 |"), std::string::npos) << alone;
  EXPECT_EQ(alone.find("MO-VLA Table 1"), std::string::npos) << alone;
  std::filesystem::remove(d + "/tables/preference_shipped.json");
  const std::string fronts = R"(, "hypervolume_reference": [-30, -30], "fronts": [
      {"task": "a", "hypervolume": 100, "expected_utility": 1.0}, {"task": "b", "hypervolume": 200, "expected_utility": 2.0}])";
  // task a: efficiency rises and safety falls with the weight; task b: efficiency dips at "balanced"
  write_report(d, "preference_film",
               {cell("a", "none", 0.5, 10, 10, "rapidly", 0.9, 9, -3), cell("a", "none", 0.5, 10, 10, "precisely", 0.1, 1, -1),
                cell("a", "none", 0.5, 10, 10, "balanced", 0.5, 5, -2), cell("b", "none", 0.5, 8, 10, "precisely", 0.1, 2, -1),
                cell("b", "none", 0.5, 8, 10, "balanced", 0.5, 1, -2), cell("b", "none", 0.5, 8, 10, "rapidly", 0.9, 6, -3)},
               fronts);
  write_file_atomic(d + "/tables/front_single_objective.json",
                    R"({"fronts": [{"task": "a", "hypervolume": 50, "expected_utility": 0.5}]})");
  const std::string md = comparison_markdown(d);
  EXPECT_NE(md.find("| stage II, FiLM head (GPI-LS) | 90.0 (54/60) | 150.0 | 1.500 | 1/2 | 2/2 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| single-objective baselines, fronts joined | – | 50.0 | 0.500 | – | – |"), std::string::npos) << md;
  EXPECT_NE(md.find("reference point (-30, -30)"), std::string::npos) << md;
  // the per-word table, ordered by the weight on efficiency
  const size_t p = md.find("| precisely | (0.10, 0.90) | 90.0 (18/20) | 1.50 | -1.00 |");
  const size_t r = md.find("| rapidly | (0.90, 0.10) | 90.0 (18/20) | 7.50 | -3.00 |");
  EXPECT_NE(p, std::string::npos) << md;
  EXPECT_NE(r, std::string::npos) << md;
  EXPECT_LT(p, r);
  // MO-VLA's settings join the comparison, and each of their policies gets its words table
  write_report(d, "preference_a_stage1", {cell("a", "none", 0.5, 6, 10, "precisely", 0.1, 2, -2),
                                          cell("a", "none", 0.5, 6, 10, "rapidly", 0.9, 2, -2)});
  write_report(d, "preference_b_start", {cell("a", "none", 0.5, 7, 10, "precisely", 0.1, 1, -1),
                                         cell("a", "none", 0.5, 8, 10, "rapidly", 0.9, 5, -4)});
  const std::string ab = comparison_markdown(d);
  EXPECT_NE(ab.find("| setting A: stage I, preference-blind BC on one style | 60.0 (12/20) |"), std::string::npos) << ab;
  EXPECT_NE(ab.find("| setting B: stage II's start (the validation gate's choice) | 75.0 (15/20) |"), std::string::npos) << ab;
  const size_t a_words = ab.find("setting A: stage I, preference-blind BC on one style, per word");
  const size_t b_words = ab.find("setting B: stage II's start (the validation gate's choice), per word");
  ASSERT_NE(a_words, std::string::npos) << ab;
  ASSERT_NE(b_words, std::string::npos) << ab;
  EXPECT_LT(a_words, b_words);
  EXPECT_NE(ab.find("| rapidly | (0.90, 0.10) | 80.0 (8/10) | 5.00 | -4.00 |", b_words), std::string::npos) << ab;
}

// Cells that give their returns' spread give each word's mean its standard error,
// sqrt(sum n sd^2) / N; one cell without it drops the errors from the whole table.
TEST(Report, WordsCarryStandardErrorsWhereCellsGiveTheirSpread) {
  const std::string d = fresh_dir("report_pref_se");
  auto with_sd = [](std::string c, double sd_eff, double sd_safe) {
    c.pop_back();  // the cell's closing brace
    return c + R"(, "returns_sd": {"efficiency": )" + std::to_string(sd_eff) + R"(, "safety": )" + std::to_string(sd_safe) + "}}";
  };
  write_report(d, "preference_shipped", {with_sd(cell("a", "none", 0.5, 9, 10, "precisely", 0.1, 1, -1), 2, 1),
                                         with_sd(cell("b", "none", 0.5, 7, 10, "precisely", 0.1, 3, -1), 4, 1)});
  const std::string md = comparison_markdown(d);
  // sqrt(10 * 4 + 10 * 16) / 20 = 0.71 and sqrt(10 + 10) / 20 = 0.22
  EXPECT_NE(md.find("| precisely | (0.10, 0.90) | 80.0 (16/20) | 2.00 ± 0.71 | -1.00 ± 0.22 |"), std::string::npos) << md;
  EXPECT_NE(md.find("± one standard error"), std::string::npos) << md;
  write_report(d, "preference_shipped", {with_sd(cell("a", "none", 0.5, 9, 10, "precisely", 0.1, 1, -1), 2, 1),
                                         cell("b", "none", 0.5, 7, 10, "precisely", 0.1, 3, -1)});
  const std::string plain = comparison_markdown(d);
  EXPECT_NE(plain.find("| precisely | (0.10, 0.90) | 80.0 (16/20) | 2.00 | -1.00 |"), std::string::npos) << plain;
  EXPECT_EQ(plain.find("±"), std::string::npos) << plain;
}

// The plots the report's commands draw (image/plot.h).
using image::kLineAxesHeight;
using image::kLineAxesLeft;
using image::kLineAxesWidth;
using image::Panel;
using image::Series;
using image::series_colour;
using image::write_lines_png;
using image::write_panels_png;

// Line plots keep the legend off the axes and give each of twelve series its own colour: every
// series' colour shows right of the axes (the legend), and a two-panel plot is two plots high.
TEST(Plot, LegendRightOfTheAxesAndTwelveColours) {
  std::vector<Series> series;
  for (int k = 0; k < 13; ++k) series.push_back({"run " + std::to_string(k), {0.1, 0.5, 0.9}, {double(k), k + 1.0, k + 0.5}, {}});
  const std::string dir = fresh_dir("plot"), one = dir + "/one.png", two = dir + "/two.png";
  write_lines_png(series, "title", "y", one, "x", true);
  const cv::Mat img = cv::imread(one, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  const int axes_right = kLineAxesLeft + kLineAxesWidth;
  auto shows = [&](const std::array<unsigned char, 3>& c, int x0, int x1) {
    for (int y = 0; y < img.rows; ++y)
      for (int x = x0; x < x1; ++x) {
        const auto& p = img.at<cv::Vec3b>(y, x);
        if (p[0] == c[0] && p[1] == c[1] && p[2] == c[2]) return true;
      }
    return false;
  };
  for (size_t k = 0; k < 12; ++k) {
    EXPECT_TRUE(shows(series_colour(k), axes_right + 8, img.cols)) << "legend colour " << k;
    for (size_t j = 0; j < k; ++j) EXPECT_NE(series_colour(k), series_colour(j));
    EXPECT_NE(series_colour(k), (std::array<unsigned char, 3>{0, 0, 0}));  // the axes' and labels' colour
  }
  write_panels_png({Panel{"a", "y", "x", series, true}, Panel{"b", "y", "x", series, false}}, two);
  const cv::Mat both = cv::imread(two, cv::IMREAD_COLOR);
  EXPECT_EQ(both.rows, 2 * img.rows);
  EXPECT_EQ(both.cols, img.cols);
}

// A series that gives errors draws a bar of y +- err at each point, and the axes make room
// for it: the colour spans many rows at the first point's column, where without errors only the
// line and the marker show; and neither bar nor marker reaches the frame (the axes' left
// column, and the rows of their top and bottom edges).
TEST(Plot, ErrorBarsSpanTheirPointsColumn) {
  const std::string dir = fresh_dir("plot_err");
  const int top = 50, bottom = 50 + kLineAxesHeight, first = kLineAxesLeft + kLineAxesWidth / 22;  // x0 + span / 20 of 1.1 spans
  struct Hits {
    int rows_at_first = 0, on_frame = 0;
  };
  auto hits = [&](const std::vector<double>& err) {
    Hits h{-1, -1};
    const std::string path = dir + "/p" + std::to_string(err.size()) + ".png";
    write_panels_png({Panel{"a", "y", "x", {Series{"run", {0.0, 1.0}, {1.0, 1.0}, err}}, true}}, path);
    const cv::Mat img = cv::imread(path, cv::IMREAD_COLOR);
    if (img.empty()) return h;
    h = {};
    const auto c = series_colour(0);
    auto is = [&](int x, int y) {
      const auto& p = img.at<cv::Vec3b>(y, x);
      return p[0] == c[0] && p[1] == c[1] && p[2] == c[2];
    };
    for (int y = 0; y < img.rows; ++y) {
      bool hit = false;
      for (int x = first - 1; x <= first + 1 && !hit; ++x) hit = is(x, y);
      h.rows_at_first += hit;
      h.on_frame += is(kLineAxesLeft, y);
    }
    for (int x = kLineAxesLeft; x <= kLineAxesLeft + kLineAxesWidth; ++x) h.on_frame += is(x, top) + is(x, bottom);
    return h;
  };
  const Hits plain = hits({}), barred = hits({0.5, 0.5});
  EXPECT_GT(plain.rows_at_first, 0);
  EXPECT_LT(plain.rows_at_first, 15);
  EXPECT_GT(barred.rows_at_first, kLineAxesHeight / 4);
  EXPECT_EQ(plain.on_frame, 0);
  EXPECT_EQ(barred.on_frame, 0);
}

}  // namespace
}  // namespace sieve::learn
