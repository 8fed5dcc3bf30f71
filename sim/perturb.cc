// Evaluation perturbations (light, background, layout, camera, distractor). See perturb.h.
#include "sim/perturb.h"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace sieve::sim {

const std::vector<std::string>& perturb_kind_names() {
  static const std::vector<std::string> names = {"light", "background", "layout", "camera", "distractor"};
  return names;
}

const char* perturb_kind_name(PerturbKind k) {
  return perturb_kind_names()[static_cast<int>(k)].c_str();
}

int Perturbation::severity(PerturbKind k) const {
  for (const auto& it : items)
    if (it.kind == k) return it.severity;
  return 0;
}

std::string Perturbation::to_string() const {
  if (items.empty()) return "none";
  std::vector<PerturbItem> s = items;
  std::sort(s.begin(), s.end(), [](auto& a, auto& b) { return a.kind < b.kind; });
  std::string out;
  for (const auto& it : s) {
    if (!out.empty()) out += "+";  // the form every parser takes, `sieve eval --perturb` too
    out += std::string(perturb_kind_name(it.kind)) + ":" + std::to_string(it.severity);
  }
  return out;
}

Perturbation Perturbation::parse(const std::string& text) {
  Perturbation p;
  if (text.empty() || text == "none") return p;
  auto valid = [] {
    std::string v;
    for (auto& n : perturb_kind_names()) v += (v.empty() ? "" : ", ") + n;
    return v;
  };
  std::string joined = text;  // kinds joined with '+' or ','
  std::replace(joined.begin(), joined.end(), '+', ',');
  std::stringstream ss(joined);
  std::string part;
  while (std::getline(ss, part, ',')) {
    auto colon = part.find(':');
    std::string name = part.substr(0, colon);
    auto& names = perturb_kind_names();
    auto it = std::find(names.begin(), names.end(), name);
    if (it == names.end())
      throw std::invalid_argument("unknown perturbation '" + name + "'; valid kinds: " + valid() +
                                  " (write kind:severity, severity 1-5, or 'none')");
    int sev = 3;
    if (colon != std::string::npos) {
      std::string s = part.substr(colon + 1);
      if (s.size() != 1 || s[0] < '1' || s[0] > '5')
        throw std::invalid_argument("perturbation '" + name + "' has severity '" + s +
                                    "'; severity must be an integer 1-5");
      sev = s[0] - '0';
    }
    PerturbKind k = static_cast<PerturbKind>(it - names.begin());
    if (p.severity(k) != 0)
      throw std::invalid_argument("perturbation '" + name + "' given twice");
    p.items.push_back({k, sev});
  }
  return p;
}

}  // namespace sieve::sim
