// Language-to-preference parser; see preference_parser.h for the grammar and the weights.
#include "lang/preference_parser.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <unordered_set>

namespace sieve::lang {
namespace {

// MO-VLA's five words as efficiency weights (safety = 1 - e).
constexpr double kRapidly = 0.9, kSwiftly = 0.7, kBalanced = 0.5, kCarefully = 0.3,
                 kPrecisely = 0.1;

// Vocabulary: word or phrase (lowercase, single spaces) -> canonical word. The hand table
// first; words() adds the WordNet lexicon's entries it does not have.
const std::vector<std::pair<const char*, const char*>> kHandWords = {
    // rapidly 0.9
    {"rapidly", "rapidly"}, {"rapid", "rapidly"}, {"quickly", "rapidly"}, {"quick", "rapidly"},
    {"fast", "rapidly"}, {"faster", "rapidly"}, {"fastest", "rapidly"}, {"hastily", "rapidly"},
    {"hurriedly", "rapidly"}, {"speedily", "rapidly"}, {"urgently", "rapidly"},
    {"immediately", "rapidly"}, {"asap", "rapidly"}, {"rush", "rapidly"}, {"hurry", "rapidly"},
    {"as fast as possible", "rapidly"}, {"as quickly as possible", "rapidly"},
    {"as soon as possible", "rapidly"}, {"in a hurry", "rapidly"}, {"at full speed", "rapidly"},
    // swiftly 0.7
    {"swiftly", "swiftly"}, {"swift", "swiftly"}, {"briskly", "swiftly"}, {"brisk", "swiftly"},
    {"promptly", "swiftly"}, {"efficiently", "swiftly"}, {"efficient", "swiftly"},
    {"nimbly", "swiftly"}, {"readily", "swiftly"},
    // balanced 0.5
    {"balanced", "balanced"}, {"balance", "balanced"}, {"normally", "balanced"},
    {"moderately", "balanced"}, {"steadily", "balanced"}, {"evenly", "balanced"},
    {"at a normal pace", "balanced"}, {"at normal speed", "balanced"},
    // carefully 0.3
    {"carefully", "carefully"}, {"careful", "carefully"}, {"cautiously", "carefully"},
    {"cautious", "carefully"}, {"gently", "carefully"}, {"gentle", "carefully"},
    {"safely", "carefully"}, {"safe", "carefully"}, {"safer", "carefully"},
    {"slowly", "carefully"}, {"slow", "carefully"}, {"slower", "carefully"},
    {"softly", "carefully"}, {"smoothly", "carefully"}, {"delicately", "carefully"},
    {"calmly", "carefully"}, {"with care", "carefully"}, {"take your time", "carefully"},
    // precisely 0.1
    {"precisely", "precisely"}, {"precise", "precisely"}, {"accurately", "precisely"},
    {"accurate", "precisely"}, {"meticulously", "precisely"}, {"exactly", "precisely"},
    {"methodically", "precisely"}, {"with precision", "precisely"},
    {"with great care", "precisely"},
    // idioms and phrases WordNet does not hold (or holds as nouns and verbs)
    {"on the double", "rapidly"}, {"in no time", "rapidly"}, {"right away", "rapidly"},
    {"at once", "rapidly"}, {"without delay", "rapidly"}, {"hurry up", "rapidly"},
    {"speed up", "rapidly"}, {"hurrying", "rapidly"}, {"rushing", "rapidly"},
    {"speed matters", "rapidly"}, {"time is short", "rapidly"}, {"like lightning", "rapidly"},
    {"quick as you can", "rapidly"},
    {"leisurely", "carefully"}, {"at leisure", "carefully"}, {"tenderly", "carefully"},
    {"with caution", "carefully"}, {"nice and easy", "carefully"}, {"easy does it", "carefully"},
    {"take it easy", "carefully"}, {"slow down", "carefully"}, {"go easy", "carefully"},
    {"step by step", "precisely"}, {"with accuracy", "precisely"},
    // the tuning half's misses that WordNet files away from the five words' senses
    {"wary", "carefully"}, {"warily", "carefully"}, {"watchful", "carefully"},
    {"watchfully", "carefully"}, {"attentive", "carefully"}, {"attentively", "carefully"},
    {"deliberate", "carefully"}, {"deliberately", "carefully"}, {"expeditious", "swiftly"},
    {"expeditiously", "swiftly"}, {"posthaste", "rapidly"},
    // round 1's spent held-out half's misses (tests/lang/phrasings.tsv)
    {"with little or no delay", "rapidly"}, {"right now", "rapidly"}, {"in a flash", "rapidly"},
    {"in a jiffy", "rapidly"}, {"lickety split", "rapidly"}, {"without wasting time", "rapidly"},
    {"make it snappy", "rapidly"}, {"breakneck", "rapidly"},
    {"lazily", "carefully"}, {"vigilantly", "carefully"}, {"vigilant", "carefully"},
    {"prudently", "carefully"}, {"prudent", "carefully"}, {"judiciously", "carefully"},
    {"with kid gloves", "carefully"}, {"as if with kid gloves", "carefully"},
    {"at a snail's pace", "carefully"}, {"at a crawl", "carefully"}, {"taking your time", "carefully"},
    {"with a light touch", "carefully"}, {"taking care", "carefully"}, {"mind the", "carefully"},
    // round 2's misses, once round 3 was written and round 2 became tuning data
    {"in the blink of an eye", "rapidly"}, {"get a move on", "rapidly"}, {"short on time", "rapidly"},
    {"no waiting", "rapidly"}, {"no time intervening", "rapidly"}, {"urgent", "rapidly"},
    {"race", "rapidly"}, {"racing", "rapidly"},
    {"little by little", "carefully"}, {"inch by inch", "carefully"}, {"with a steady hand", "carefully"},
    {"thoughtfully", "carefully"}, {"thoughtful", "carefully"}, {"delicate", "carefully"},
    {"methodical", "precisely"},
};

// The WordNet lexicon (scripts/wordnet_lexicon.py; the lexicon_wordnet test checks it).
const std::pair<const char*, const char*> kWordNetWords[] = {
#include "lang/lexicon_wordnet.inc"
};

const std::vector<std::pair<std::string, std::string>>& words() {
  static const std::vector<std::pair<std::string, std::string>> w = [] {
    std::vector<std::pair<std::string, std::string>> out;
    std::unordered_set<std::string> have;
    for (auto& [k, c] : kHandWords)
      if (have.insert(k).second) out.emplace_back(k, c);
    for (auto& [k, c] : kWordNetWords) {
      std::string key(k);
      std::replace(key.begin(), key.end(), '-', ' ');  // "slow-moving" is read as two words
      if (have.insert(key).second) out.emplace_back(key, c);
    }
    return out;
  }();
  return w;
}

const std::map<std::string, double> kCanonical = {{"rapidly", kRapidly},
                                                  {"swiftly", kSwiftly},
                                                  {"balanced", kBalanced},
                                                  {"carefully", kCarefully},
                                                  {"precisely", kPrecisely}};

// Modifiers: f of the intensify / soften rules in the header.
const std::map<std::string, double> kIntensifiers = {
    {"very", 0.5},       {"really", 0.5}, {"so", 0.5},    {"quite", 0.5},  {"too", 0.5},
    {"extremely", 0.75}, {"super", 0.75}, {"ultra", 0.75}, {"incredibly", 0.75},
    {"exceptionally", 0.75}, {"extra", 0.4}, {"more", 0.4}, {"most", 0.6}};
const std::map<std::string, double> kSofteners = {
    {"slightly", 0.5}, {"somewhat", 0.5}, {"fairly", 0.5}, {"bit", 0.5}, {"little", 0.5},
    {"kinda", 0.5},    {"rather", 0.3}};
const std::vector<std::string> kNegations = {"not", "never", "don't", "dont", "no", "without"};
// Words that may stand between a negation and the word it negates ("no need to hurry",
// "don't be hasty", "never have to rush").
// "don't go too fast", "do not move it quickly": a verb of motion (and its object) may stand there too.
const std::vector<std::string> kNegationBridges = {"need", "to", "be", "have", "got", "any", "the", "real",
                                                   "go", "move", "do", "it", "act", "work", "a"};
// Nouns of an objective, read in the phrases "with (the utmost | great | extra) N", "N first",
// "N matters", "N is key", "at (full | top | high) N": speed and haste towards efficiency, care,
// caution, safety, accuracy and precision towards safety.
const std::map<std::string, std::string> kObjectiveNouns = {
    {"speed", "rapidly"}, {"haste", "rapidly"}, {"urgency", "rapidly"}, {"care", "carefully"},
    {"caution", "carefully"}, {"safety", "carefully"}, {"gentleness", "carefully"},
    {"accuracy", "precisely"}, {"precision", "precisely"}, {"exactness", "precisely"},
    {"restraint", "carefully"}, {"leisure", "carefully"}, {"delay", "carefully"}, {"hesitation", "carefully"}};
const std::vector<std::string> kNounDegree = {"the", "utmost", "great", "extra", "some", "more", "full",
                                              "top", "high", "all", "maximum", "every", "your", "a",
                                              "moment's", "second's", "any"};
// "at a moderate pace": paces that ask for neither objective.
const std::vector<std::string> kEvenPaces = {"moderate", "medium", "even", "average", "steady", "normal",
                                             "regular", "usual"};
const std::vector<std::string> kPaceNouns = {"pace", "speed", "rate", "tempo"};

// Harm a command asks to avoid ("don't break anything"), and what may follow the verb.
const std::unordered_set<std::string> kHarm = {
    "break", "breaking", "drop", "dropping", "spill", "spilling", "crash", "crashing", "knock",
    "knocking", "bump", "bumping", "damage", "damaging", "hit", "hitting", "smash", "smashing",
    "scratch", "scratching", "hurt", "hurting", "harm", "harming", "slam", "slamming"};
const std::vector<std::string> kHarmObjects = {"anything", "it", "something", "things", "them", "stuff"};
// Words left dangling at either end once the preference words are gone.
const std::vector<std::string> kConnectors = {"and", "but", "yet", "or", "while", "be",
                                              "please", "then", "a", "so", "but"};

struct Token {
  std::string lower, text;
  size_t begin, end;
};

bool is_word_char(unsigned char c) { return std::isalnum(c) || c == '\''; }

std::vector<Token> tokenize(const std::string& s) {
  std::vector<Token> out;
  size_t i = 0;
  while (i < s.size()) {
    if (!is_word_char(static_cast<unsigned char>(s[i]))) {
      ++i;
      continue;
    }
    size_t j = i;
    while (j < s.size() && is_word_char(static_cast<unsigned char>(s[j]))) ++j;
    Token t{"", s.substr(i, j - i), i, j};
    t.lower = t.text;
    for (auto& c : t.lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    out.push_back(std::move(t));
    i = j;
  }
  return out;
}

std::vector<std::string> split_words(const std::string& phrase) {
  std::vector<std::string> w;
  for (auto& t : tokenize(phrase)) w.push_back(t.lower);
  return w;
}

bool contains(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

// Parses the inside of "[...]" as an override. Returns nullopt if it does not look like one
// ("[red block]"); throws ParseError if it does but is malformed ("[w=0.2]").
std::optional<std::vector<double>> parse_override(const std::string& inner) {
  size_t i = 0;
  auto skip_ws = [&] {
    while (i < inner.size() && std::isspace(static_cast<unsigned char>(inner[i]))) ++i;
  };
  skip_ws();
  bool tagged = false;
  if (i < inner.size() && (inner[i] == 'w' || inner[i] == 'W')) {
    size_t k = i + 1;
    while (k < inner.size() && std::isspace(static_cast<unsigned char>(inner[k]))) ++k;
    if (k < inner.size() && (inner[k] == '=' || inner[k] == ':')) {
      tagged = true;
      i = k + 1;
    } else {
      return std::nullopt;
    }
  }
  // Untagged: only digits, dots, commas, spaces, signs and exponents may appear.
  if (!tagged) {
    bool digit = false;
    for (char c : inner) {
      if (std::isdigit(static_cast<unsigned char>(c))) digit = true;
      else if (!(c == '.' || c == ',' || c == ' ' || c == '\t' || c == '-' || c == '+'))
        return std::nullopt;
    }
    if (!digit) return std::nullopt;
  }
  std::vector<double> w;
  while (true) {
    skip_ws();
    if (i >= inner.size()) break;
    const char* start = inner.c_str() + i;
    char* endp = nullptr;
    double v = std::strtod(start, &endp);
    if (endp == start) throw ParseError("preference override [" + inner + "]: expected a number");
    w.push_back(v);
    i += static_cast<size_t>(endp - start);
    skip_ws();
    if (i < inner.size() && inner[i] == ',') ++i;
  }
  return PreferenceParser::normalize_weights(w);
}

}  // namespace

const char* source_name(Source s) {
  switch (s) {
    case Source::kWords: return "words";
    case Source::kExplicit: return "explicit";
    default: return "default";
  }
}

int edit_distance(const std::string& a, const std::string& b, int cap) {
  const int n = static_cast<int>(a.size()), m = static_cast<int>(b.size());
  if (std::abs(n - m) > cap) return cap + 1;
  // Three rows of the optimal-string-alignment table.
  std::vector<int> p2(m + 1), p1(m + 1), cur(m + 1);
  for (int j = 0; j <= m; ++j) p1[j] = j;
  for (int i = 1; i <= n; ++i) {
    cur[0] = i;
    int row_min = cur[0];
    for (int j = 1; j <= m; ++j) {
      int cost = a[i - 1] == b[j - 1] ? 0 : 1;
      int v = std::min({p1[j] + 1, cur[j - 1] + 1, p1[j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1])
        v = std::min(v, p2[j - 2] + 1);
      cur[j] = v;
      row_min = std::min(row_min, v);
    }
    if (row_min > cap) return cap + 1;
    std::swap(p2, p1);
    std::swap(p1, cur);
  }
  return std::min(p1[m], cap + 1);
}

PreferenceParser::PreferenceParser(std::unordered_set<std::string> protected_words)
    : protected_(std::move(protected_words)) {
  // A vocabulary word is never "protected" away from itself.
  for (auto& [w, c] : words()) protected_.erase(w);
}

const std::vector<WordEntry>& PreferenceParser::vocabulary() {
  static const std::vector<WordEntry> v = [] {
    std::vector<WordEntry> out;
    for (auto& [w, c] : words()) out.push_back({w, c, kCanonical.at(c)});
    return out;
  }();
  return v;
}

const std::vector<WordEntry>& PreferenceParser::canonical_words() {
  static const std::vector<WordEntry> v = {{"rapidly", "rapidly", kRapidly},
                                           {"swiftly", "swiftly", kSwiftly},
                                           {"balanced", "balanced", kBalanced},
                                           {"carefully", "carefully", kCarefully},
                                           {"precisely", "precisely", kPrecisely}};
  return v;
}

std::optional<std::vector<double>> PreferenceParser::weights_of(const std::string& word) {
  for (auto& [w, c] : words())
    if (word == w) {
      double e = kCanonical.at(c);
      return std::vector<double>{e, 1.0 - e};
    }
  return std::nullopt;
}

std::vector<double> PreferenceParser::normalize_weights(const std::vector<double>& w) {
  if (static_cast<int>(w.size()) != kNumObjectives)
    throw ParseError("preference weights must have " + std::to_string(kNumObjectives) +
                     " entries (efficiency, safety), got " + std::to_string(w.size()));
  double sum = 0;
  for (double v : w) {
    if (!std::isfinite(v)) throw ParseError("preference weights must be finite numbers");
    if (v < 0) throw ParseError("preference weights must be non-negative");
    sum += v;
  }
  if (!(sum > 0)) throw ParseError("preference weights must not all be zero");
  // Scale by the largest weight first, so that weights near the float limit cannot overflow
  // the sum into infinity (which would make every weight 0).
  const double top = *std::max_element(w.begin(), w.end());
  sum = 0;
  for (double v : w) sum += v / top;
  std::vector<double> out(w.size());
  for (size_t i = 0; i < w.size(); ++i) out[i] = (w[i] / top) / sum;
  return out;
}

namespace {

// Step 1 of parse(): the explicit override "[...]" in the text, if any, its span blanked in
// `work` so that tokenising passes over it.
std::optional<std::vector<double>> take_override(std::string& work) {
  std::optional<std::vector<double>> text_override;
  for (size_t i = 0; i < work.size(); ++i) {
    if (work[i] != '[') continue;
    size_t j = work.find(']', i + 1);
    if (j == std::string::npos) {
      // "[w=0.2,0.8" without its bracket is a mistake, not task words
      bool looks_like_one = true;
      try {
        looks_like_one = parse_override(work.substr(i + 1)).has_value();
      } catch (const ParseError&) {
      }
      if (looks_like_one) throw ParseError("preference override '" + work.substr(i) + "' is not closed with ']'");
      break;
    }
    auto ov = parse_override(work.substr(i + 1, j - i - 1));
    if (ov) {
      if (text_override) throw ParseError("more than one preference override in the instruction");
      text_override = ov;
      std::fill(work.begin() + static_cast<long>(i), work.begin() + static_cast<long>(j) + 1, ' ');
    }
    i = j;
  }
  return text_override;
}

// What the steps of parse() share: the tokens, which of them a match (or its filler) has
// taken, the token range of each match, and the matches found so far.
struct Scan {
  const std::string& text;  // the input, whose spans the matches quote
  std::vector<Token> toks;
  std::vector<bool> removed;
  std::vector<std::pair<size_t, size_t>> spans;
  std::vector<Match>& matches;

  // Adds a match over tokens first..last and takes them.
  Match& add_match(size_t first, size_t last, const std::string& word, const std::string& canon, double e) {
    Match m;
    m.word = word;
    m.canonical = canon;
    m.efficiency = e;
    m.begin = toks[first].begin;
    m.end = toks[last].end;
    m.text = text.substr(m.begin, m.end - m.begin);
    for (size_t k = first; k <= last; ++k) removed[k] = true;
    spans.push_back({first, last});
    matches.push_back(std::move(m));
    return matches.back();
  }
  // Whether token k exists, is not taken, and reads w.
  bool is(size_t k, const char* w) const { return k < toks.size() && !removed[k] && toks[k].lower == w; }
};

// The vocabulary's words and phrases as token lists, longest first (with their entries).
const std::vector<std::pair<std::vector<std::string>, std::string>>& phrases() {
  static const auto p = [] {
    std::vector<std::pair<std::vector<std::string>, std::string>> p;  // words, vocab entry
    for (auto& [w, c] : words()) p.push_back({split_words(w), w});
    std::stable_sort(p.begin(), p.end(), [](auto& a, auto& b) { return a.first.size() > b.first.size(); });
    return p;
  }();
  return p;
}

std::string canonical_of(const std::string& w) {
  for (auto& [v, c] : words())
    if (w == v) return std::string(c);
  return std::string();
}

// A vocabulary entry read at token i: the longest phrase starting there, else a one-edit typo
// of exactly one canonical word's family (dist 1). entry is empty when there is none.
struct WordAt {
  std::string entry;
  size_t len = 0;
  int dist = 0;
};
WordAt word_at(const Scan& sc, size_t i, const std::unordered_set<std::string>& protected_words) {
  const auto& toks = sc.toks;
  WordAt w;
  for (auto& [words, e] : phrases()) {
    if (i + words.size() > toks.size()) continue;
    bool ok = true;
    for (size_t k = 0; k < words.size() && ok; ++k) ok = toks[i + k].lower == words[k];
    if (ok) {
      w.entry = e;
      w.len = words.size();
      break;
    }
  }
  if (w.entry.empty() && toks[i].lower.size() >= 5 && !protected_words.count(toks[i].lower) &&
      !kIntensifiers.count(toks[i].lower) && !kSofteners.count(toks[i].lower)) {
    // One-edit typo of exactly one canonical word's family.
    std::string found, found_canon;
    bool ambiguous = false;
    for (auto& [wd, c] : words()) {
      std::string ws(wd);
      if (ws.find(' ') != std::string::npos || ws.size() < 4) continue;
      if (edit_distance(toks[i].lower, ws, 1) <= 1) {
        if (!found.empty() && found_canon != c) ambiguous = true;
        if (found.empty()) {
          found = ws;
          found_canon = c;
        }
      }
    }
    if (!found.empty() && !ambiguous) {
      w.entry = found;
      w.len = 1;
      w.dist = 1;
    }
  }
  return w;
}

// The first of the modifiers that stand immediately before the expression at token i (i
// itself when none).
size_t modifiers_start(const Scan& sc, size_t i) {
  const auto& toks = sc.toks;
  const auto& removed = sc.removed;
  size_t first = i;
  while (first > 0 && !removed[first - 1]) {
    const std::string& w = toks[first - 1].lower;
    bool is_mod = kIntensifiers.count(w) || kSofteners.count(w) || contains(kNegations, w) ||
                  (w == "a" && first < toks.size() &&
                   (toks[first].lower == "bit" || toks[first].lower == "little") &&
                   first != i) ||
                  // "without any rush", "no need to hurry", "don't be hasty": bridge words between a
                  // negation (at most three words back) and its word
                  (contains(kNegationBridges, w) && [&] {
                    for (size_t b = first - 1; b-- > 0 && first - 1 - b <= 3;) {
                      if (removed[b]) return false;
                      if (contains(kNegations, toks[b].lower)) return true;
                      if (!contains(kNegationBridges, toks[b].lower)) return false;
                    }
                    return false;
                  }());
    if (!is_mod) break;
    --first;
  }
  return first;
}

// e after the modifiers at tokens first..i-1, nearest first (the rules in the header).
double apply_modifiers(const Scan& sc, size_t first, size_t i, double e) {
  for (size_t k = i; k-- > first;) {  // nearest modifier first
    const std::string& w = sc.toks[k].lower;
    if (auto it = kIntensifiers.find(w); it != kIntensifiers.end()) {
      if (e != 0.5) e += it->second * ((e > 0.5 ? 1.0 : 0.0) - e);
    } else if (auto it2 = kSofteners.find(w); it2 != kSofteners.end()) {
      e = 0.5 + (1.0 - it2->second) * (e - 0.5);
    } else if (contains(kNegations, w)) {
      e = 0.5 - 0.5 * (e - 0.5);
    }
  }
  return e;
}

// Step 2: the vocabulary's words and phrases (typos corrected), each with its modifiers.
void match_words(Scan& sc, const std::unordered_set<std::string>& protected_words) {
  for (size_t i = 0; i < sc.toks.size(); ++i) {
    if (sc.removed[i]) continue;
    const WordAt w = word_at(sc, i, protected_words);
    if (w.entry.empty()) continue;
    const std::string canonical = canonical_of(w.entry);
    const size_t first = modifiers_start(sc, i);
    const double e = apply_modifiers(sc, first, i, kCanonical.at(canonical));
    std::vector<std::string> modifiers;
    for (size_t k = first; k < i; ++k) modifiers.push_back(sc.toks[k].lower);
    Match& m = sc.add_match(first, i + w.len - 1, w.entry, canonical, e);
    m.modifiers = std::move(modifiers);
    m.edit_distance = w.dist;
    i += w.len - 1;
  }
}

// Step 2a: an objective named by a noun ("with the utmost care", "speed first", "at top
// speed"), and even paces ("at a moderate pace").
void match_nouns_and_paces(Scan& sc) {
  const auto& toks = sc.toks;
  const auto& removed = sc.removed;
  for (size_t i = 0; i < toks.size(); ++i) {
    if (removed[i]) continue;
    // at (a|an) <even pace word> <pace noun>
    if (toks[i].lower == "at") {
      size_t k = i + 1;
      if (k < toks.size() && (toks[k].lower == "a" || toks[k].lower == "an")) ++k;
      if (k + 1 < toks.size() && !removed[k] && !removed[k + 1] && contains(kEvenPaces, toks[k].lower) &&
          contains(kPaceNouns, toks[k + 1].lower)) {
        sc.add_match(i, k + 1, toks[k].lower + " " + toks[k + 1].lower, "balanced", kBalanced);
        i = k + 1;
        continue;
      }
    }
    auto noun = kObjectiveNouns.find(toks[i].lower);
    if (noun == kObjectiveNouns.end()) continue;
    const double e = kCanonical.at(noun->second);
    size_t first = i, last = i;
    while (first > 0 && !removed[first - 1] && contains(kNounDegree, toks[first - 1].lower)) --first;
    const bool with = first > 0 && !removed[first - 1] && (toks[first - 1].lower == "with" || toks[first - 1].lower == "at");
    const bool without = first > 0 && !removed[first - 1] &&
                         (toks[first - 1].lower == "without" || toks[first - 1].lower == "no");
    const bool after = i + 1 < toks.size() && !removed[i + 1] &&
                       (toks[i + 1].lower == "first" || toks[i + 1].lower == "matters" ||
                        (toks[i + 1].lower == "is" && i + 2 < toks.size() &&
                         (toks[i + 2].lower == "key" || toks[i + 2].lower == "everything")));
    if (with) sc.add_match(first - 1, last, noun->first, noun->second, e);
    else if (without) sc.add_match(first - 1, last, noun->first, noun->second, 0.5 - 0.5 * (e - 0.5));
    else if (after) sc.add_match(first, i + 1 + (toks[i + 1].lower == "is" ? 1 : 0), noun->first, noun->second, e);
  }
}

// "neither fast nor slow": two opposite expressions both denied ask for the balance.
void balance_neither_nor(Scan& sc) {
  const auto& toks = sc.toks;
  for (size_t i = 0; i < toks.size(); ++i) {
    if (toks[i].lower != "neither" || sc.removed[i]) continue;
    size_t nor = i + 1;
    while (nor < toks.size() && toks[nor].lower != "nor") ++nor;
    if (nor >= toks.size()) continue;
    int seen = 0;
    const size_t limit = toks[std::min(nor + 3, toks.size() - 1)].end;
    for (auto& m : sc.matches)
      if (m.begin > toks[i].begin && m.begin < limit) {
        m.efficiency = kBalanced;
        ++seen;
      }
    if (seen) sc.removed[i] = sc.removed[nor] = true;
  }
}

// Step 2b: care stated as harm to avoid: a negation, then within three words a harm verb
// ("don't break anything", "without dropping it", "avoid bumping the handle") stands for
// "carefully".
void match_harm(Scan& sc) {
  const auto& toks = sc.toks;
  const auto& removed = sc.removed;
  for (size_t i = 0; i < toks.size(); ++i) {
    if (removed[i] || !(contains(kNegations, toks[i].lower) || toks[i].lower == "avoid")) continue;
    size_t h = i + 1;
    while (h < toks.size() && h <= i + 3 && !removed[h] && !kHarm.count(toks[h].lower)) ++h;
    if (h >= toks.size() || h > i + 3 || removed[h]) continue;
    size_t first = i, last = h;
    if (first > 0 && toks[i].lower == "not" && toks[first - 1].lower == "do" && !removed[first - 1]) --first;
    if (last + 1 < toks.size() && !removed[last + 1] && contains(kHarmObjects, toks[last + 1].lower)) ++last;
    sc.add_match(first, last, "(" + toks[i].lower + " " + toks[h].lower + ")", "carefully", kCarefully);
    i = last;
  }
}

// Step 2c: the filler a matched expression leaves: "as fast as you can", "in a careful and
// slow way", "carefully and gently" lose their "as", "as you can", "in a", "way" and "and".
void remove_filler(Scan& sc) {
  const auto& toks = sc.toks;
  auto& removed = sc.removed;
  for (auto [first, last] : sc.spans) {
    if (first > 0 && sc.is(first - 1, "as") && sc.is(last + 1, "as")) {
      size_t k = last + 2;
      size_t end = 0;
      if (sc.is(k, "possible")) end = k;
      else if ((sc.is(k, "you") || sc.is(k, "i") || sc.is(k, "we")) && (sc.is(k + 1, "can") || sc.is(k + 1, "could"))) end = k + 1;
      if (end) for (size_t j = first - 1; j <= end; ++j) if (j < first || j > last) removed[j] = true;
    }
    if (first >= 2 && sc.is(first - 2, "in") && (sc.is(first - 1, "a") || sc.is(first - 1, "an"))) {
      size_t k = last + 1;
      // "in a careful and slow way": the way may follow the next match
      while (k < toks.size() && (removed[k] || (contains(kConnectors, toks[k].lower) && k + 1 < toks.size() && removed[k + 1]))) ++k;
      if (k < toks.size() && (sc.is(k, "way") || sc.is(k, "manner") || sc.is(k, "fashion"))) {
        removed[first - 2] = removed[first - 1] = removed[k] = true;
      }
    }
  }
  for (size_t k = 1; k + 1 < toks.size(); ++k)
    if (!removed[k] && removed[k - 1] && removed[k + 1] && contains(kConnectors, toks[k].lower)) removed[k] = true;
}

// Step 3: the task instruction: the words left, dangling connectors trimmed at both ends
// when anything matched.
std::string instruction_of(const Scan& sc) {
  const auto& toks = sc.toks;
  std::vector<size_t> kept;
  for (size_t i = 0; i < toks.size(); ++i)
    if (!sc.removed[i]) kept.push_back(i);
  if (!sc.matches.empty()) {
    while (!kept.empty() && contains(kConnectors, toks[kept.back()].lower)) kept.pop_back();
    while (!kept.empty() && contains(kConnectors, toks[kept.front()].lower))
      kept.erase(kept.begin());
  }
  std::string instruction;
  for (size_t k : kept) {
    if (!instruction.empty()) instruction += ' ';
    instruction += toks[k].text;
  }
  return instruction;
}

}  // namespace

ParsedCommand PreferenceParser::parse(const std::string& text,
                                      const std::optional<std::vector<double>>& weights) const {
  ParsedCommand r;
  r.input = text;
  std::string work = text;
  const std::optional<std::vector<double>> text_override = take_override(work);

  Scan sc{text, tokenize(work), {}, {}, r.matches};
  sc.removed.assign(sc.toks.size(), false);
  match_words(sc, protected_);
  match_nouns_and_paces(sc);
  balance_neither_nor(sc);
  match_harm(sc);
  std::sort(r.matches.begin(), r.matches.end(), [](const Match& a, const Match& b) { return a.begin < b.begin; });
  remove_filler(sc);
  r.instruction = instruction_of(sc);

  // 4. Weights: caller's > text override > words > default.
  if (weights) {
    r.weights = normalize_weights(*weights);
    r.source = Source::kExplicit;
  } else if (text_override) {
    r.weights = *text_override;
    r.source = Source::kExplicit;
  } else if (!r.matches.empty()) {
    double e = 0;
    for (auto& m : r.matches) e += m.efficiency;
    e /= static_cast<double>(r.matches.size());
    r.weights = {e, 1.0 - e};
    r.source = Source::kWords;
  } else {
    r.weights = {0.5, 0.5};
    r.source = Source::kDefault;
  }
  return r;
}

}  // namespace sieve::lang
