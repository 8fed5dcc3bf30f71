// Tests of the language-to-preference parser: the five MO-VLA words, synonyms, phrases,
// modifiers, typos, overrides, instruction splitting and input edge cases.
#include "lang/preference_parser.h"

#include <gtest/gtest.h>

#include <cmath>

using sieve::lang::edit_distance;
using sieve::lang::ParseError;
using sieve::lang::PreferenceParser;
using sieve::lang::Source;

namespace {

double eff(const sieve::lang::ParsedCommand& p) { return p.weights.at(0); }

TEST(EditDistance, CountsOneEditKinds) {
  EXPECT_EQ(edit_distance("carefully", "carefully"), 0);
  EXPECT_EQ(edit_distance("carefuly", "carefully"), 1);   // deletion
  EXPECT_EQ(edit_distance("carefullly", "carefully"), 1); // insertion
  EXPECT_EQ(edit_distance("carefulky", "carefully"), 1);  // substitution
  EXPECT_EQ(edit_distance("cafreully", "carefully", 3), 2);
  EXPECT_EQ(edit_distance("qiuckly", "quickly"), 1);      // transposition
  EXPECT_EQ(edit_distance("abc", "xyz", 1), 2);           // capped at cap + 1
  EXPECT_EQ(edit_distance("", "ab", 5), 2);
}

TEST(Parser, FiveCanonicalWordsHaveTheDocumentedWeights) {
  PreferenceParser p;
  const std::pair<const char*, double> cases[] = {
      {"rapidly", 0.9}, {"swiftly", 0.7}, {"balanced", 0.5}, {"carefully", 0.3}, {"precisely", 0.1}};
  for (auto& [w, e] : cases) {
    auto r = p.parse(std::string("open the drawer ") + w);
    EXPECT_EQ(r.instruction, "open the drawer") << w;
    EXPECT_EQ(r.source, Source::kWords) << w;
    ASSERT_EQ(r.weights.size(), 2u);
    EXPECT_NEAR(r.weights[0], e, 1e-12) << w;
    EXPECT_NEAR(r.weights[0] + r.weights[1], 1.0, 1e-12);
    ASSERT_EQ(r.matches.size(), 1u);
    EXPECT_EQ(r.matches[0].canonical, w);
    EXPECT_EQ(r.matches[0].edit_distance, 0);
  }
  // Efficiency falls monotonically from rapidly to precisely.
  auto& cw = PreferenceParser::canonical_words();
  ASSERT_EQ(cw.size(), 5u);
  for (size_t i = 1; i < cw.size(); ++i) EXPECT_LT(cw[i].efficiency, cw[i - 1].efficiency);
}

TEST(Parser, SynonymsMapToTheirFamily) {
  PreferenceParser p;
  const std::pair<const char*, const char*> cases[] = {
      {"quickly", "rapidly"},   {"fast", "rapidly"},      {"hastily", "rapidly"},
      {"briskly", "swiftly"},   {"efficiently", "swiftly"}, {"normally", "balanced"},
      {"gently", "carefully"},  {"slowly", "carefully"},  {"safely", "carefully"},
      {"cautiously", "carefully"}, {"accurately", "precisely"}, {"meticulously", "precisely"}};
  for (auto& [w, c] : cases) {
    auto r = p.parse(std::string("press the button ") + w);
    ASSERT_EQ(r.matches.size(), 1u) << w;
    EXPECT_EQ(r.matches[0].canonical, c) << w;
    EXPECT_EQ(r.matches[0].word, w);
    EXPECT_EQ(r.instruction, "press the button") << w;
  }
}

TEST(Parser, WordAtTheStartAndCaseAndPunctuation) {
  PreferenceParser p;
  auto r = p.parse("Carefully, open the Drawer.");
  EXPECT_EQ(r.instruction, "open the Drawer");
  EXPECT_NEAR(eff(r), 0.3, 1e-12);
  EXPECT_EQ(r.matches.at(0).text, "Carefully");
  EXPECT_EQ(r.matches.at(0).begin, 0u);
  EXPECT_EQ(r.matches.at(0).end, 9u);
}

TEST(Parser, PhrasesAreMatchedWhole) {
  PreferenceParser p;
  auto r = p.parse("close the window as fast as possible");
  EXPECT_EQ(r.instruction, "close the window");
  ASSERT_EQ(r.matches.size(), 1u);
  EXPECT_EQ(r.matches[0].word, "as fast as possible");
  EXPECT_NEAR(eff(r), 0.9, 1e-12);
  auto r2 = p.parse("turn the faucet off with care");
  EXPECT_EQ(r2.instruction, "turn the faucet off");
  EXPECT_NEAR(eff(r2), 0.3, 1e-12);
}

TEST(Parser, IntensifiersPushTowardTheExtreme) {
  PreferenceParser p;
  double base = eff(p.parse("open the door carefully"));
  double very = eff(p.parse("open the door very carefully"));
  double extremely = eff(p.parse("open the door extremely carefully"));
  double very_very = eff(p.parse("open the door very very carefully"));
  EXPECT_NEAR(very, 0.15, 1e-12);       // 0.3 + 0.5 (0 - 0.3)
  EXPECT_NEAR(extremely, 0.075, 1e-12); // 0.3 + 0.75 (0 - 0.3)
  EXPECT_LT(very, base);
  EXPECT_LT(extremely, very);
  EXPECT_LT(very_very, very);
  EXPECT_NEAR(eff(p.parse("open the door very quickly")), 0.95, 1e-12);
  EXPECT_NEAR(eff(p.parse("open the door very balanced")), 0.5, 1e-12);
  auto r = p.parse("open the door extremely quickly");
  EXPECT_EQ(r.instruction, "open the door");
  ASSERT_EQ(r.matches.at(0).modifiers.size(), 1u);
  EXPECT_EQ(r.matches[0].modifiers[0], "extremely");
  EXPECT_EQ(r.matches[0].text, "extremely quickly");
}

TEST(Parser, SoftenersAndNegation) {
  PreferenceParser p;
  EXPECT_NEAR(eff(p.parse("pick up the block slightly faster")), 0.7, 1e-12);
  EXPECT_NEAR(eff(p.parse("pick up the block a bit quickly")), 0.7, 1e-12);
  auto r = p.parse("pick up the block a bit quickly");
  EXPECT_EQ(r.instruction, "pick up the block");
  // "not too fast": too 0.9 -> 0.95, not -> 0.5 - 0.5 * 0.45
  EXPECT_NEAR(eff(p.parse("move the block not too fast")), 0.275, 1e-12);
  EXPECT_NEAR(eff(p.parse("don't rush, open the drawer")), 0.3, 1e-12);
  EXPECT_EQ(p.parse("don't rush, open the drawer").instruction, "open the drawer");
}

TEST(Parser, SeveralWordsAreAveraged) {
  PreferenceParser p;
  auto r = p.parse("open the drawer quickly but carefully");
  EXPECT_EQ(r.instruction, "open the drawer");
  ASSERT_EQ(r.matches.size(), 2u);
  EXPECT_NEAR(eff(r), (0.9 + 0.3) / 2, 1e-12);
}

TEST(Parser, TyposWithinOneEdit) {
  PreferenceParser p;
  for (const char* w : {"carefuly", "carefullly", "qiuckly", "swfitly", "precisly", "rapdily"}) {
    auto r = p.parse(std::string("open the drawer ") + w);
    ASSERT_EQ(r.matches.size(), 1u) << w;
    EXPECT_EQ(r.matches[0].edit_distance, 1) << w;
    EXPECT_EQ(r.instruction, "open the drawer") << w;
    EXPECT_EQ(r.source, Source::kWords);
  }
  EXPECT_EQ(p.parse("open the drawer carefuly").matches[0].canonical, "carefully");
  // Two edits are not corrected.
  auto two = p.parse("open the drawer cafreully");
  EXPECT_TRUE(two.matches.empty());
  EXPECT_EQ(two.source, Source::kDefault);
  EXPECT_EQ(two.instruction, "open the drawer cafreully");
  // Short words (< 5 letters) are not corrected: "last" is not "fast".
  EXPECT_TRUE(p.parse("press the last button").matches.empty());
}

TEST(Parser, ProtectedTaskWordsAreNotCorrected) {
  // "swifty" is one edit from "swiftly"; as a protected task word it must stay.
  PreferenceParser plain;
  EXPECT_EQ(plain.parse("push the swifty block").matches.size(), 1u);
  PreferenceParser guarded({"swifty"});
  auto r = guarded.parse("push the swifty block");
  EXPECT_TRUE(r.matches.empty());
  EXPECT_EQ(r.instruction, "push the swifty block");
}

TEST(Parser, NoWordsGivesTheDefault) {
  PreferenceParser p;
  auto r = p.parse("open the drawer");
  EXPECT_EQ(r.source, Source::kDefault);
  EXPECT_EQ(r.instruction, "open the drawer");
  EXPECT_NEAR(eff(r), 0.5, 1e-12);
  // Intensifiers alone are not preferences and stay in the instruction.
  auto r2 = p.parse("push the very red block");
  EXPECT_TRUE(r2.matches.empty());
  EXPECT_EQ(r2.instruction, "push the very red block");
}

TEST(Parser, ExplicitOverrideInText) {
  PreferenceParser p;
  auto r = p.parse("open the drawer quickly [w=0.2,0.8]");
  EXPECT_EQ(r.source, Source::kExplicit);
  EXPECT_NEAR(r.weights[0], 0.2, 1e-12);
  EXPECT_NEAR(r.weights[1], 0.8, 1e-12);
  EXPECT_EQ(r.instruction, "open the drawer");
  EXPECT_EQ(r.matches.size(), 1u);  // still reported
  auto r2 = p.parse("[w = 1 3] open the drawer");
  EXPECT_NEAR(r2.weights[0], 0.25, 1e-12);  // normalised
  EXPECT_EQ(r2.instruction, "open the drawer");
  auto r3 = p.parse("open the drawer [0.6, 0.4]");
  EXPECT_NEAR(r3.weights[0], 0.6, 1e-12);
  // Brackets that are not overrides are left alone.
  auto r4 = p.parse("push the [red] block");
  EXPECT_EQ(r4.source, Source::kDefault);
  EXPECT_EQ(r4.instruction, "push the red block");
}

TEST(Parser, MalformedOverridesThrow) {
  PreferenceParser p;
  EXPECT_THROW(p.parse("open [w=0.2]"), ParseError);
  EXPECT_THROW(p.parse("open [w=0.2,0.3,0.5]"), ParseError);
  EXPECT_THROW(p.parse("open [w=-1,2]"), ParseError);
  EXPECT_THROW(p.parse("open [w=0,0]"), ParseError);
  EXPECT_THROW(p.parse("open [w=nan,1]"), ParseError);
  EXPECT_THROW(p.parse("open [w=inf,1]"), ParseError);
  EXPECT_THROW(p.parse("open [w=abc]"), ParseError);
  EXPECT_THROW(p.parse("open [w=0.5,0.5] [w=0.5,0.5]"), ParseError);
  EXPECT_THROW(p.parse("open the drawer [w=0.2,0.8"), ParseError);  // not closed
  EXPECT_THROW(p.parse("open the drawer [0.2, 0.8"), ParseError);
  // a bracket that opens task words is still words
  EXPECT_EQ(p.parse("push the [red block").source, Source::kDefault);
}

TEST(Parser, WeightsNearTheFloatLimitStillNormalise) {
  // the sum of the two overflows to infinity; the ratio is what counts
  auto w = PreferenceParser::normalize_weights({1e308, 1e308});
  EXPECT_DOUBLE_EQ(w[0], 0.5);
  EXPECT_DOUBLE_EQ(w[1], 0.5);
  w = PreferenceParser::normalize_weights({1e308, 3e307});
  EXPECT_NEAR(w[0], 1 / 1.3, 1e-12);
  EXPECT_NEAR(w[0] + w[1], 1.0, 1e-12);
}

TEST(Parser, CallerWeightsWinOverEverything) {
  PreferenceParser p;
  auto r = p.parse("open the drawer quickly [w=0.2,0.8]", std::vector<double>{3, 1});
  EXPECT_EQ(r.source, Source::kExplicit);
  EXPECT_NEAR(r.weights[0], 0.75, 1e-12);
  EXPECT_EQ(r.instruction, "open the drawer");
  EXPECT_THROW(p.parse("x", std::vector<double>{1}), ParseError);
  EXPECT_THROW(p.parse("x", std::vector<double>{NAN, 1}), ParseError);
  EXPECT_THROW(p.parse("x", std::vector<double>{-0.1, 1}), ParseError);
}

TEST(Parser, EdgeInputs) {
  PreferenceParser p;
  EXPECT_EQ(p.parse("").instruction, "");
  EXPECT_EQ(p.parse("").source, Source::kDefault);
  auto only = p.parse("carefully");
  EXPECT_EQ(only.instruction, "");
  EXPECT_EQ(only.source, Source::kWords);
  EXPECT_EQ(p.parse("[").instruction, "");
  EXPECT_EQ(p.parse("]]][[[w=").source, Source::kDefault);
  std::string bin("open\0the\xff\xfe drawer", 20);
  EXPECT_NO_THROW(p.parse(bin));
  std::string long_text(100000, 'a');
  EXPECT_NO_THROW(p.parse(long_text + " quickly"));
  EXPECT_EQ(p.parse(long_text + " quickly").matches.size(), 1u);
}

TEST(Parser, VocabularyIsConsistent) {
  for (auto& e : PreferenceParser::vocabulary()) {
    auto w = PreferenceParser::weights_of(e.word);
    ASSERT_TRUE(w.has_value()) << e.word;
    EXPECT_NEAR((*w)[0], e.efficiency, 1e-12);
    // Each entry parses as itself.
    auto r = PreferenceParser().parse("do the task " + e.word);
    ASSERT_EQ(r.matches.size(), 1u) << e.word;
    EXPECT_EQ(r.matches[0].word, e.word);
    EXPECT_EQ(r.matches[0].canonical, e.canonical);
  }
  EXPECT_FALSE(PreferenceParser::weights_of("drawer").has_value());
}

}  // namespace
