// Task registry and helpers shared by the suites.
#include <algorithm>
#include <stdexcept>

#include "sim/task.h"

namespace sieve::sim {

std::unique_ptr<Task> make_mw8_task(const std::string& name);   // tasks_mw8.cc
std::unique_ptr<Task> make_goal_task(const std::string& name);  // tasks_goal.cc

const std::vector<std::string>& suite_names() {
  static const std::vector<std::string> s = {"mw8", "goal"};
  return s;
}

const std::vector<std::string>& task_names(const std::string& suite) {
  static const std::vector<std::string> mw8 = {"button-press", "window-open", "drawer-open",
                                               "hammer",       "drawer-close", "door-open",
                                               "faucet-close", "faucet-open"};
  static const std::vector<std::string> goal = {"goal-press-red",    "goal-press-blue",
                                                "goal-red-to-plate", "goal-blue-to-plate",
                                                "goal-open-drawer",  "goal-close-drawer"};
  if (suite == "mw8") return mw8;
  if (suite == "goal") return goal;
  throw std::invalid_argument("unknown suite '" + suite + "'; valid suites: mw8, goal, all");
}

const std::vector<std::string>& all_task_names() {
  static const std::vector<std::string> all = [] {
    std::vector<std::string> v = task_names("mw8");
    for (auto& t : task_names("goal")) v.push_back(t);
    return v;
  }();
  return all;
}

static std::string valid_list() {
  std::string s = "suites: mw8, goal, all; tasks:";
  for (auto& t : all_task_names()) s += " " + t;
  return s;
}

static std::vector<std::string> resolve_one(const std::string& name) {
  if (name == "all") return all_task_names();
  if (name == "mw8" || name == "goal") return task_names(name);
  auto& all = all_task_names();
  if (std::find(all.begin(), all.end(), name) != all.end()) return {name};
  throw std::invalid_argument("unknown suite or task '" + name + "'; valid " + valid_list());
}

std::vector<std::string> resolve_tasks(const std::string& names) {
  std::vector<std::string> out;
  size_t start = 0;
  while (true) {
    size_t comma = names.find(',', start);
    std::string item = names.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (item.empty()) throw std::invalid_argument("empty name in suite list '" + names + "'; valid " + valid_list());
    for (auto& t : resolve_one(item))
      if (std::find(out.begin(), out.end(), t) == out.end()) out.push_back(t);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

std::unique_ptr<Task> make_task(const std::string& name) {
  auto& mw8 = task_names("mw8");
  if (std::find(mw8.begin(), mw8.end(), name) != mw8.end()) return make_mw8_task(name);
  auto& goal = task_names("goal");
  if (std::find(goal.begin(), goal.end(), name) != goal.end()) return make_goal_task(name);
  throw std::invalid_argument("unknown task '" + name + "'; valid " + valid_list());
}

Vec3 site_pos(const mjData* d, int site) {
  return {d->site_xpos[3 * site], d->site_xpos[3 * site + 1], d->site_xpos[3 * site + 2]};
}

Vec3 body_pos(const mjData* d, int body) {
  return {d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]};
}

ExpertParams expert_style(double w_eff) {
  w_eff = std::min(1.0, std::max(0.0, w_eff));
  return {0.35 + 0.65 * w_eff, 0.6 * (1.0 - w_eff)};
}

double style_preference(const ExpertParams& p) {
  return std::min(1.0, std::max(0.0, (p.speed - 0.35) / 0.65));
}

double sample_range(Rng& rng, double lo, double hi, double shift) {
  if (shift <= 0) return uniform(rng, lo, hi);
  double u = uniform(rng, 0.3 * shift, shift);
  return (rng() & 1) ? hi + u : lo - u;
}

}  // namespace sieve::sim
