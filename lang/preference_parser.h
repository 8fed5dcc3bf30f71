// Language to preference (MO-VLA §3.3): splits a command such as "open the drawer carefully"
// into the task instruction the policy reads ("open the drawer") and a weight vector over the
// objectives (efficiency, safety) that conditions the FiLM head.
//
// Vocabulary. MO-VLA's five words, as efficiency weights e (safety = 1 - e):
//   rapidly 0.9 · swiftly 0.7 · balanced 0.5 · carefully 0.3 · precisely 0.1
// plus common synonyms of each (quickly, fast → rapidly; gently, safely, slowly → carefully;
// accurately, meticulously → precisely; …), idioms ("on the double", "nice and easy", "step by
// step"), and the WordNet lexicon (lang/lexicon_wordnet.inc, made by scripts/wordnet_lexicon.py
// from WordNet 3.0's synonyms, pertainyms, similar-to and antonym links of the five words'
// senses: "gingerly", "unhurriedly", "pronto", "recklessly", …). See kHandWords in
// preference_parser.cc for the hand table. Also read: objective nouns ("with the utmost care",
// "speed first", "at top speed"), even paces ("at a moderate pace", "neither fast nor slow"),
// harm to avoid ("don't break anything", "without dropping it": carefully), and the filler a
// matched expression leaves ("as fast as you can", "in a careful and slow way").
//
// Modifiers in front of a word, applied right to left:
//   intensifiers push e toward its extreme (0 or 1):   e' = e + f (x - e),  x = e > 0.5 ? 1 : 0
//     very/really/so/quite 0.5 · extremely/super/ultra/incredibly 0.75 · extra/more 0.4
//   softeners pull e toward 0.5:                       e' = 0.5 + (1 - f)(e - 0.5)
//     slightly/somewhat/fairly/bit 0.5 · moderately-as-modifier is not one (it is a word)
//   negation ("not", "never", "don't", "no", "without"; "without any rush") mirrors and halves:
//   e' = 0.5 - 0.5 (e - 0.5)
// Balanced (0.5) is unchanged by any modifier. Several preference words are averaged.
//
// Typos. A word of 5 or more letters within one edit (insertion, deletion, substitution
// or transposition of neighbours) of exactly one vocabulary word matches it, unless the
// word is itself protected (a task word such as the policy tokenizer's vocabulary).
//
// Explicit override. "[w=0.2,0.8]" (also "[w = 0.2 0.8]", "[0.2,0.8]") anywhere in the
// text, or weights passed by the caller, set the weights directly (normalised to sum 1);
// the caller's weights win over the text's. Malformed overrides throw ParseError.
//
// Thread-safety: a PreferenceParser is immutable after construction; parse() is const and
// may be called from any number of threads.
#pragma once
#include <optional>
#include <stdexcept>
#include <string>
#include <unordered_set>
#include <vector>

namespace sieve::lang {

// Objective names, in weight order.
inline const std::vector<std::string>& objective_names() {
  static const std::vector<std::string> k{"efficiency", "safety"};
  return k;
}
constexpr int kNumObjectives = 2;

// A malformed explicit override or caller weight vector (the server answers 400).
struct ParseError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

enum class Source { kDefault, kWords, kExplicit };
const char* source_name(Source s);  // "default" | "words" | "explicit"

// One preference expression found in the text.
struct Match {
  std::string text;        // as written, modifiers included ("very carefully")
  std::string word;        // the vocabulary word it matched ("carefully", "gently", "as fast as possible")
  std::string canonical;   // the MO-VLA word it stands for ("carefully")
  std::vector<std::string> modifiers;  // e.g. {"very"}
  int edit_distance = 0;   // 1 for a corrected typo
  double efficiency = 0.5; // e after modifiers
  size_t begin = 0, end = 0;  // byte span in the input
};

struct ParsedCommand {
  std::string input;             // the raw text
  std::string instruction;       // the task instruction with preference words removed
  std::vector<double> weights;   // (efficiency, safety), sum 1
  Source source = Source::kDefault;
  std::vector<Match> matches;    // every preference expression found (even when overridden)
};

// One entry of the vocabulary (for /v1/model and documentation).
struct WordEntry {
  std::string word;
  std::string canonical;
  double efficiency;
};

class PreferenceParser {
 public:
  // protected_words: lowercase words that are never typo-corrected (task vocabulary).
  explicit PreferenceParser(std::unordered_set<std::string> protected_words = {});

  // Parses `text`. `weights`, if given, overrides everything (source explicit); it must have
  // kNumObjectives finite, non-negative entries with a positive sum (ParseError otherwise).
  ParsedCommand parse(const std::string& text,
                      const std::optional<std::vector<double>>& weights = std::nullopt) const;

  // The whole vocabulary (words, synonyms and phrases) in table order.
  static const std::vector<WordEntry>& vocabulary();
  // The five MO-VLA words with their weights, in order rapidly … precisely.
  static const std::vector<WordEntry>& canonical_words();
  // Weights (e, 1 - e) of a canonical word or synonym (exact match); nullopt if unknown.
  static std::optional<std::vector<double>> weights_of(const std::string& word);

  // Validates and normalises a weight vector to sum 1 (ParseError if invalid).
  static std::vector<double> normalize_weights(const std::vector<double>& w);

 private:
  std::unordered_set<std::string> protected_;
};

// Optimal-string-alignment distance (Damerau-Levenshtein without repeated edits of one
// substring), capped: returns cap + 1 as soon as the distance must exceed `cap`.
int edit_distance(const std::string& a, const std::string& b, int cap = 2);

}  // namespace sieve::lang
