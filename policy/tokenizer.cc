// The word-level instruction tokenizer and its vocabulary. See tokenizer.h.
#include "policy/tokenizer.h"

#include <algorithm>
#include <cctype>
#include <set>
#include <stdexcept>

namespace sieve::policy {

Tokenizer::Tokenizer() : words_{"<pad>", "<unk>"}, index_{{"<pad>", 0}, {"<unk>", 1}} {}

Tokenizer Tokenizer::from_words(std::vector<std::string> words) {
  if (words.size() < 2 || words[0] != "<pad>" || words[1] != "<unk>")
    throw std::invalid_argument("tokenizer vocabulary must start with <pad>, <unk>");
  Tokenizer t;
  t.words_ = std::move(words);
  t.index_.clear();
  for (size_t i = 0; i < t.words_.size(); ++i) {
    if (!t.index_.emplace(t.words_[i], static_cast<int32_t>(i)).second)
      throw std::invalid_argument("tokenizer vocabulary has a duplicate word: " + t.words_[i]);
  }
  return t;
}

Tokenizer Tokenizer::build(const std::vector<std::string>& instructions) {
  std::set<std::string> uniq;
  for (auto& s : instructions)
    for (auto& w : split(s)) uniq.insert(w);
  std::vector<std::string> words = {"<pad>", "<unk>"};
  for (auto& w : uniq)
    if (w != "<pad>" && w != "<unk>") words.push_back(w);
  return from_words(std::move(words));
}

std::vector<std::string> Tokenizer::split(const std::string& text) {
  std::vector<std::string> out;
  std::string cur;
  for (unsigned char ch : text) {
    if (std::isalnum(ch) || ch == '\'') {
      cur.push_back(static_cast<char>(std::tolower(ch)));
    } else if (!cur.empty()) {
      out.push_back(cur);
      cur.clear();
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

int32_t Tokenizer::id(const std::string& word) const {
  auto it = index_.find(word);
  return it == index_.end() ? kUnk : it->second;
}

std::vector<int32_t> Tokenizer::encode(const std::string& text, int max_len) const {
  std::vector<int32_t> ids;
  for (auto& w : split(text)) {
    if (max_len >= 0 && static_cast<int>(ids.size()) >= max_len) break;
    ids.push_back(id(w));
  }
  return ids;
}

}  // namespace sieve::policy
