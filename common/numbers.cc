// Strict parsing of numbers a user typed: the whole text one finite number. See numbers.h.
#include "common/numbers.h"

#include <cctype>
#include <cmath>
#include <cstdlib>

namespace sieve {

std::optional<double> parse_finite(const std::string& text) {
  if (text.empty() || std::isspace(static_cast<unsigned char>(text[0]))) return std::nullopt;
  char* end = nullptr;
  double v = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

}  // namespace sieve
