// The preference parser on phrasings it was not written from (tests/lang/phrasings.tsv): the
// direction each one asks for (towards efficiency, towards safety, balanced, both named, or
// none), on the tuning rounds and on the newest round, held out: no rule was written against it.
// Prints every round's accuracy. Tuning misses are listed (rules may be written against them);
// held-out misses are counted only.
//
// Measured 2026-12-18 (the goal for held-out phrasings is 95 %):
//   round 1's held-out half, before its misses became rules: 114/135 = 84.4 %
//   round 2, written after that, with the parser as round 1 had left it: 92/123 = 74.8 %
//   round 2 after round 1's 21 misses became rules (idioms, four adverbs, negation across
//   "need to" and "be"): 100/123 = 81.3 %
//   round 3 (173 lines, written by someone who had not read the parser), with the parser as
//   round 2 had left it: 112/173 = 64.7 %
//   round 3 after the WordNet gloss pass (scripts/wordnet_lexicon.py: adverbs, adjectives and
//   verbs read through their definitions) and round 2's misses as rules: 120/173 = 69.4 %
// so the test holds a 67 % floor on round 3 against regressions; the goal is not reached.
#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "lang/preference_parser.h"

namespace sieve::lang {
namespace {

constexpr double HELD_OUT_FLOOR = 0.67;  // round 3 measured 69.4 % (see above)

struct Phrasing {
  std::string text, expect;
  int round = 1;
};

std::vector<Phrasing> load() {
  std::ifstream in(std::string(SIEVE_SOURCE_DIR) + "/tests/lang/phrasings.tsv");
  std::vector<Phrasing> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto tab = line.find('\t');
    if (tab == std::string::npos) continue;
    Phrasing p{line.substr(0, tab), line.substr(tab + 1)};
    if (const auto t2 = p.expect.find('\t'); t2 != std::string::npos) {
      p.round = std::stoi(p.expect.substr(t2 + 1));
      p.expect = p.expect.substr(0, t2);
    }
    out.push_back(p);
  }
  return out;
}

// Round 1's old held-out half (spent; reported for comparison with its measured 84.4 %).
bool round1_held_out(const std::string& text) {
  return crc32(0, reinterpret_cast<const Bytef*>(text.data()), static_cast<uInt>(text.size())) % 2 == 1;
}

bool direction_ok(const ParsedCommand& c, const std::string& expect) {
  const double e = c.weights[0];
  if (expect == "eff") return e > 0.5 + 1e-9;
  if (expect == "safe") return e < 0.5 - 1e-9;
  if (expect == "bal") return std::fabs(e - 0.5) < 1e-9 && c.source == Source::kWords;
  if (expect == "mix") {  // both objectives named: strictly between the two
    double lo = 1, hi = 0;
    for (const auto& m : c.matches) lo = std::min(lo, m.efficiency), hi = std::max(hi, m.efficiency);
    return lo < 0.5 && hi > 0.5 && e > lo + 1e-9 && e < hi - 1e-9;
  }
  if (expect == "none") return c.source == Source::kDefault;
  ADD_FAILURE() << "unknown direction '" << expect << "'";
  return false;
}

TEST(Phrasings, HeldOutDirectionsHoldTheirMeasuredFloor) {
  const auto all = load();
  ASSERT_GE(all.size(), 500u) << "tests/lang/phrasings.tsv";
  PreferenceParser parser;
  // Per round: [r] accuracy; round 1's spent held-out half apart. The newest round is held out.
  int held_out = 1;
  for (const auto& p : all) held_out = std::max(held_out, p.round);
  std::vector<int> n(held_out + 1, 0), ok(held_out + 1, 0);
  int n_half = 0, ok_half = 0;
  for (const auto& p : all) {
    const auto c = parser.parse(p.text);
    const bool good = direction_ok(c, p.expect);
    ++n[p.round];
    ok[p.round] += good;
    if (p.round == 1 && round1_held_out(p.text)) ++n_half, ok_half += good;
    if (!good && p.round < held_out)
      std::printf("tuning miss (round %d): \"%s\" (%s) -> e %.3f, task \"%s\"\n", p.round, p.text.c_str(),
                  p.expect.c_str(), c.weights[0], c.instruction.c_str());
  }
  int n_tune = 0, ok_tune = 0;
  for (int r = 1; r < held_out; ++r) n_tune += n[r], ok_tune += ok[r];
  std::printf("phrasings: tuning (rounds 1..%d) %d/%d = %.1f %% (round 1's old held-out half %d/%d = %.1f %%)\n",
              held_out - 1, ok_tune, n_tune, 100.0 * ok_tune / n_tune, ok_half, n_half, 100.0 * ok_half / n_half);
  for (int r = 1; r <= held_out; ++r)
    std::printf("phrasings: round %d%s %d/%d = %.1f %%\n", r, r == held_out ? " (held out)" : "", ok[r], n[r],
                100.0 * ok[r] / n[r]);
  EXPECT_GE(n[held_out], 100);
  EXPECT_GE(ok[held_out], HELD_OUT_FLOOR * n[held_out])
      << "held-out (round " << held_out << ") direction accuracy fell below its measured floor";
  EXPECT_GE(ok_tune, 0.95 * n_tune) << "tuning direction accuracy below 95 %";
}

TEST(Phrasings, TheFiveWordsKeepTheirWeights) {
  PreferenceParser parser;
  const std::pair<const char*, double> five[] = {
      {"rapidly", 0.9}, {"swiftly", 0.7}, {"balanced", 0.5}, {"carefully", 0.3}, {"precisely", 0.1}};
  for (auto [w, e] : five) {
    const auto c = parser.parse(std::string("open the drawer ") + w);
    EXPECT_DOUBLE_EQ(c.weights[0], e) << w;
    EXPECT_EQ(c.instruction, "open the drawer") << w;
  }
}

TEST(Phrasings, TheTaskLosesTheWholeExpression) {
  PreferenceParser parser;
  const std::pair<const char*, const char*> cases[] = {
      {"open the drawer as fast as you can", "open the drawer"},
      {"hurry up and open the drawer", "open the drawer"},
      {"open the drawer in a careful and slow way", "open the drawer"},
      {"open the drawer quickly but don't break anything", "open the drawer"},
      {"put the red block on the plate without dropping it", "put the red block on the plate"},
      {"press the red button as precisely as possible", "press the red button"},
      {"close the window carefully and gently", "close the window"},
  };
  for (auto [in, task] : cases) EXPECT_EQ(parser.parse(in).instruction, task) << in;
  // Both objectives named: between the two.
  const auto c = parser.parse("quickly but don't break anything");
  EXPECT_GT(c.weights[0], 0.3);
  EXPECT_LT(c.weights[0], 0.9);
  EXPECT_EQ(c.matches.size(), 2u);
}

}  // namespace
}  // namespace sieve::lang
