// Strict number parsing for user input (flags, lists, weights): the whole text must be one
// finite number, so "0.5abc", "nan", "inf" and "1e999" are refused rather than read as 0.5,
// NaN or infinity.
#pragma once
#include <optional>
#include <string>

namespace sieve {

std::optional<double> parse_finite(const std::string& text);

}  // namespace sieve
