// Word-level tokenizer for instructions: lowercase, split on anything that is not a letter,
// digit or apostrophe. Id 0 is <pad>, id 1 is <unk>; other words get ids in sorted order
// so that the same instruction list always gives the same vocabulary. The vocabulary is
// stored in checkpoints. Immutable after construction: thread-safe for encode().
#pragma once
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace sieve::policy {

class Tokenizer {
 public:
  static constexpr int32_t kPad = 0;
  static constexpr int32_t kUnk = 1;
  // An empty vocabulary: only <pad> and <unk>.
  Tokenizer();
  // The vocabulary of every word in `instructions`.
  static Tokenizer build(const std::vector<std::string>& instructions);
  // From a stored word list (index = id); words[0..1] must be "<pad>", "<unk>".
  static Tokenizer from_words(std::vector<std::string> words);
  // Lowercased words of `text`, in order.
  static std::vector<std::string> split(const std::string& text);
  // Token ids of `text`, unknown words -> kUnk, truncated to max_len (if >= 0). No padding.
  std::vector<int32_t> encode(const std::string& text, int max_len = -1) const;
  int32_t id(const std::string& word) const;
  const std::vector<std::string>& words() const { return words_; }
  int size() const { return static_cast<int>(words_.size()); }

 private:
  std::vector<std::string> words_;
  std::unordered_map<std::string, int32_t> index_;
};

}  // namespace sieve::policy
