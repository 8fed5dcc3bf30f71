// Text forms of grid entries: perturbation and preference lists as written. See grid_spec.h.
#include "eval/grid_spec.h"

#include <algorithm>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "common/numbers.h"
#include "lang/preference_parser.h"

namespace sieve::eval {
std::vector<std::string> split_list(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string part;
  while (std::getline(ss, part, sep))
    if (!part.empty()) out.push_back(part);
  return out;
}

sim::Perturbation parse_perturbation_entry(const std::string& text) { return sim::Perturbation::parse(text); }

std::vector<sim::Perturbation> parse_perturbation_list(const std::string& text) {
  std::vector<sim::Perturbation> out;
  for (const auto& p : split_list(text, ';')) {
    if (p.find('+') != std::string::npos) {
      out.push_back(parse_perturbation_entry(p));
    } else {
      for (const auto& it : split_list(p, ',')) out.push_back(sim::Perturbation::parse(it));
    }
  }
  return out;
}

PreferenceSpec preference_from_weights(double efficiency, double safety) {
  std::vector<double> w;
  try {
    w = lang::PreferenceParser::normalize_weights({efficiency, safety});
  } catch (const std::exception& e) {
    throw std::invalid_argument(std::string("bad preference weights: ") + e.what());
  }
  char buf[64];
  std::snprintf(buf, sizeof buf, "%g,%g", efficiency, safety);
  PreferenceSpec p;
  p.label = buf;
  p.w = {static_cast<float>(w[0]), static_cast<float>(w[1])};
  return p;
}

PreferenceSpec parse_preference_item(const std::string& item) {
  PreferenceSpec p;
  p.label = item;
  if (item.find_first_of("0123456789") == 0) {
    auto parts = split_list(item, ',');
    std::vector<double> w;
    try {
      for (auto& x : parts) {
        auto v = parse_finite(x);
        if (!v) throw std::invalid_argument(x);
        w.push_back(*v);
      }
      w = lang::PreferenceParser::normalize_weights(w);
    } catch (const std::exception&) {
      throw std::invalid_argument("bad preference weights '" + item +
                                  "': write two non-negative numbers such as 0.3,0.7");
    }
    p.w = {static_cast<float>(w[0]), static_cast<float>(w[1])};
    return p;
  }
  lang::PreferenceParser parser;
  auto parsed = parser.parse(item);
  if (parsed.source == lang::Source::kDefault && item != "balanced") {
    std::string words;
    for (auto& c : lang::PreferenceParser::canonical_words()) words += " " + c.word;
    throw std::invalid_argument("no preference word in '" + item + "'; try:" + words +
                                " or weights like 0.3,0.7");
  }
  p.w = {static_cast<float>(parsed.weights[0]), static_cast<float>(parsed.weights[1])};
  return p;
}

std::vector<PreferenceSpec> parse_preference_list(const std::string& text) {
  std::vector<PreferenceSpec> out;
  for (const auto& item : split_list(text, ';')) out.push_back(parse_preference_item(item));
  if (out.empty()) throw std::invalid_argument("the preference list is empty");
  return out;
}

}  // namespace sieve::eval
