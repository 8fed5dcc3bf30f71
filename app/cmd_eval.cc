// `sieve eval`: the evaluation grid (tasks x perturbations x keep ratios x preferences x
// episodes) of a checkpoint in headless MuJoCo; JSON, Markdown tables and a Pareto plot.
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "app/cli.h"
#include "common/files.h"
#include "common/numbers.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "eval/eval.h"
#include "eval/grid_spec.h"
#include "eval/remote_policy.h"
#include "image/plot.h"
#include "policy/checkpoint.h"

namespace sieve::app {
namespace {

struct EvalArgs {
  std::string model, suite = "all", keep = "0.5", perturb = "none", preference = "balanced", json, markdown,
              plot, ranking = "learned";
  int episodes = 10, workers = 2, exec = 2;
  uint64_t seed = 1000000;
  // A remote policy (--policy-url) instead of --model.
  std::string policy_url, protocol = "sieve", action_map = "auto", unnorm_key;
  std::vector<std::string> policy_headers;
  int timeout_ms = 10000, retries = 2, image_size = 0, max_policy_errors = 5;
  bool openvla_oft = false;
};

eval::RemotePolicy remote_of(const EvalArgs& a) {
  eval::RemotePolicy p;
  try {
    p.url = a.policy_url;
    if (a.protocol == "sieve") p.protocol = eval::RemoteProtocol::kSieve;
    else if (a.protocol == "openvla") p.protocol = eval::RemoteProtocol::kOpenVla;
    else throw std::invalid_argument("--protocol must be sieve or openvla");
    for (const auto& h : a.policy_headers) p.headers.push_back(eval::parse_header_line(h));
    p.timeout_ms = a.timeout_ms;
    p.retries = a.retries;
    p.image_size = a.image_size;
    p.action_map = eval::parse_action_map(a.action_map);
    p.openvla_oft = a.openvla_oft;
    p.unnorm_key = a.unnorm_key;
    p.max_consecutive_errors = a.max_policy_errors;
    if (p.openvla_oft && p.protocol != eval::RemoteProtocol::kOpenVla)
      throw std::invalid_argument("--openvla-oft goes with --protocol openvla");
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  return p;
}

// The report's fronts as the plot draws them: a panel per front, titled with its task,
// perturbation, keep ratio, hypervolume and expected utility.
std::vector<image::FrontPlot> front_plots(const eval::EvalReport& r) {
  std::vector<image::FrontPlot> out;
  for (const auto& f : r.fronts) {
    char title[160];
    std::snprintf(title, sizeof title, "%s %s k=%.2f HV %.0f EU %.2f", f.task.c_str(), f.perturbation.c_str(),
                  f.keep_ratio, f.hypervolume, f.expected_utility);
    out.push_back({title, f.points, f.labels});
  }
  return out;
}

int run_eval(const EvalArgs& a) {
  eval::EvalGrid g;
  try {
    g.tasks = sim::resolve_tasks(a.suite);
    g.perturbations = eval::parse_perturbation_list(a.perturb);
    g.keep_ratios.clear();
    for (const auto& k : eval::split_list(a.keep, ',')) {
      auto v = parse_finite(k);
      if (!v) throw std::invalid_argument("--keep: '" + k + "' is not a number (write keep ratios like 0.3,0.5)");
      g.keep_ratios.push_back(*v);
    }
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  try {
    g.preferences = eval::parse_preference_list(a.preference);
  } catch (const std::invalid_argument& e) {
    throw UsageError(a.preference.empty() ? "--preference is empty" : e.what());
  }
  g.episodes = a.episodes;
  g.workers = a.workers;
  g.seed = a.seed;
  g.exec_steps = a.exec;
  if (a.ranking == "fastv") g.ranking = policy::Ranking::kFastV;
  else if (a.ranking != "learned") throw UsageError("--ranking must be learned or fastv");
  try {
    g.validate();
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (a.model.empty() == a.policy_url.empty())
    throw UsageError("name the policy to evaluate: --model CHECKPOINT or --policy-url URL (one of them)");
  // Under mpirun every rank runs its share of the grid and gets the whole report; rank 0
  // alone shows progress and writes (common/ranks.h).
  Progress bar("eval", static_cast<long>(ranks::share(g.total_episodes())), !ranks::root());
  long ok = 0, errors = 0;
  auto tick = [&](const eval::EvalEpisode& e) {
    ok += e.success && !e.policy_error;
    errors += e.policy_error;
    bar.tick(1, std::to_string(ok) + " ok" + (errors ? ", " + std::to_string(errors) + " policy errors" : ""));
  };
  eval::EvalReport rep;
  if (!a.policy_url.empty()) {
    const eval::RemotePolicy remote = remote_of(a);
    try {
      rep = eval::evaluate_remote(remote, g, {}, tick);
    } catch (const eval::PolicyCallError& e) {
      bar.finish();
      throw std::runtime_error(std::string("cannot use the policy at ") + eval::public_url(remote.url) + ": " + e.what());
    } catch (const std::invalid_argument& e) {
      bar.finish();
      throw UsageError(e.what());
    }
  } else {
    auto ck = policy::load_checkpoint(a.model);
    auto pol = ck.make_policy();
    if (g.exec_steps > pol.config().chunk)
      throw UsageError("--exec must be 1.." + std::to_string(pol.config().chunk) + " (the policy's action chunk)");
    rep = eval::evaluate(pol, ck.tokenizer, g, {}, tick);
  }
  bar.finish();
  if (!ranks::root()) return 0;
  auto j = rep.to_json();
  if (!a.model.empty()) j["model"] = a.model;
  if (rep.policy.is_object()) {
    const auto& c = rep.policy["calls"];
    std::fprintf(stderr, "sieve eval: %ld decisions from %s in %.1f s: %.1f decisions/s on %d workers, %.2f ms a call, "
                 "%ld retries, %d policy errors\n", c["decisions"].get<long>(), rep.policy["url"].get<std::string>().c_str(),
                 c["seconds"].get<double>(), c["decisions_per_s"].get<double>(), c["workers"].get<int>(),
                 c["mean_call_ms"].get<double>(), c["retries"].get<long>(), rep.policy_errors());
  }
  j["grid"] = {{"episodes", g.episodes}, {"seed", g.seed}, {"exec_steps", g.exec_steps}, {"ranking", a.ranking}};
  std::string md = rep.markdown();
  std::printf("%s\n", md.c_str());
  if (!a.json.empty()) write_file_atomic(a.json, j.dump(2) + "\n");
  // F.json -> F.md and F_fronts.png beside it (the extension of the file name only)
  const std::string stem = a.json.empty() ? "" : std::filesystem::path(a.json).replace_extension().string();
  std::string mdpath = a.markdown.empty() && !a.json.empty() ? stem + ".md" : a.markdown;
  if (!mdpath.empty()) write_file_atomic(mdpath, md);
  std::string plot = a.plot.empty() && !a.json.empty() ? stem + "_fronts.png" : a.plot;
  if (!plot.empty() && g.preferences.size() > 1) {
    image::write_fronts_png(front_plots(rep), plot);
    std::printf("wrote %s\n", plot.c_str());
  } else if (!a.plot.empty()) {
    std::fprintf(stderr, "sieve eval: no Pareto-front plot written to %s: it needs two or more preferences\n",
                 a.plot.c_str());
  }
  if (!a.json.empty()) std::printf("wrote %s and %s\n", a.json.c_str(), mdpath.c_str());
  return 0;
}

CommandRegistrar eval_reg("eval", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<EvalArgs>();
  auto* s = root.add_subcommand("eval", "evaluate a checkpoint over tasks x perturbations x keep ratios x preferences");
  s->add_option("--model", a->model, "checkpoint to evaluate (or --policy-url)");
  s->add_option("--policy-url", a->policy_url,
                "evaluate the policy served at this URL instead (http(s)://host:port[/prefix]; docs/remote-policies.md)");
  s->add_option("--protocol", a->protocol, "the remote's wire format: sieve (POST /v1/act) or openvla (POST /act, json-numpy)")
      ->capture_default_str();
  s->add_option("--policy-header", a->policy_headers, "header sent with every policy call, 'Name: value' (repeatable; never printed)");
  s->add_option("--timeout-ms", a->timeout_ms, "per-try timeout of a policy call")->capture_default_str();
  s->add_option("--retries", a->retries, "retries of a policy call after connection errors, timeouts, 429 and 5xx")
      ->capture_default_str();
  s->add_option("--max-policy-errors", a->max_policy_errors, "stop after this many episodes in a row with a policy error")
      ->capture_default_str();
  s->add_option("--image-size", a->image_size, "frame side sent to the remote (0: its /v1/model's, or 64)")->capture_default_str();
  s->add_option("--action-map", a->action_map,
                "how the remote's actions map onto (dx, dy, dz, grip): auto, sieve, xyz-rpy-grip, xyz-rpy-grip01, xyz-rpy-closegrip")
      ->capture_default_str();
  s->add_flag("--openvla-oft", a->openvla_oft, "OpenVLA-OFT keys: full_image, wrist_image, state, and the whole action chunk back");
  s->add_option("--unnorm-key", a->unnorm_key, "OpenVLA's unnorm_key (dataset statistics) sent with each call");
  s->add_option("--suite", a->suite, "mw8, goal, all, a task, or a comma-separated list of these")->capture_default_str();
  s->add_option("--episodes", a->episodes, "episodes per cell")->capture_default_str();
  s->add_option("--keep", a->keep, "keep ratios, e.g. 0.3,0.5,0.7")->capture_default_str();
  s->add_option("--perturb", a->perturb,
                "perturbations, e.g. none,light:3,background:3 (each its own column; "
                "join kinds with + to combine: light:3+camera:2)")->capture_default_str();
  s->add_option("--preference", a->preference,
                "preferences separated by ';': words (rapidly;carefully) or weights (0.9,0.1;0.5,0.5)")->capture_default_str();
  s->add_option("--seed", a->seed, "first episode seed of every cell")
      ->check(kNonNegativeInteger)
      ->capture_default_str();
  s->add_option("--workers", a->workers, "worker threads")->capture_default_str();
  s->add_option("--exec", a->exec, "actions executed per predicted chunk")->capture_default_str();
  s->add_option("--ranking", a->ranking, "token ranking: learned (PARL-VLA scorer) or fastv (baseline)")->capture_default_str();
  s->add_option("--json", a->json, "write results as JSON (plus .md tables and _fronts.png)");
  s->add_option("--markdown", a->markdown, "write the Markdown tables here");
  s->add_option("--plot", a->plot, "write the Pareto-front plot here (PNG)");
  return [a] { return run_eval(*a); };
});

}  // namespace
}  // namespace sieve::app
