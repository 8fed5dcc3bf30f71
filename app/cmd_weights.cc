// `sieve weights A.ckpt B.ckpt`: how far two checkpoints of one architecture lie apart, slice
// by slice — e.g. a data-parallel run on N ranks against one process, or what a fine-tune
// moved. Prints a table and, with --json, writes the figures.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "app/cli.h"
#include "common/files.h"
#include "policy/checkpoint.h"

namespace sieve::app {
namespace {

struct WeightsArgs {
  std::string a, b, json_out;
};

policy::Checkpoint load_or_usage(const std::string& path) {
  try {
    return policy::load_checkpoint(path);
  } catch (const std::exception& e) {
    throw UsageError(e.what());
  }
}

int run_weights(const WeightsArgs& a) {
  const auto ca = load_or_usage(a.a), cb = load_or_usage(a.b);
  const auto pa = ca.make_policy(), pb = cb.make_policy();
  const auto& wa = pa.params();
  const auto& wb = pb.params();
  if (wa.slices().size() != wb.slices().size())
    throw UsageError("the checkpoints hold different architectures (" + std::to_string(wa.slices().size()) + " and " +
                     std::to_string(wb.slices().size()) + " tensors)");
  double max_abs = 0, sq = 0, sq_a = 0;
  size_t differ = 0, n = 0;
  nlohmann::json slices = nlohmann::json::array();
  for (size_t s = 0; s < wa.slices().size(); ++s) {
    const auto& sa = wa.slice(s);
    const auto& sb = wb.slice(s);
    if (sa.name != sb.name || sa.shape != sb.shape)
      throw UsageError("the checkpoints hold different architectures (tensor " + sa.name + " against " + sb.name + ")");
    double m = 0;
    for (size_t i = 0; i < sa.size; ++i) {
      const double x = wa.ptr(s)[i], y = wb.ptr(s)[i], d = std::fabs(x - y);
      m = std::max(m, d);
      sq += d * d;
      sq_a += x * x;
      differ += x != y;
    }
    n += sa.size;
    max_abs = std::max(max_abs, m);
    slices.push_back({{"name", sa.name}, {"max_abs_diff", m}});
  }
  const double rms = std::sqrt(sq / std::max<size_t>(1, n)), rel = std::sqrt(sq / std::max(1e-300, sq_a));
  std::printf("%zu weights, %zu differ; max |a-b| %.3g, rms %.3g, |a-b|/|a| %.3g\n", n, differ, max_abs, rms, rel);
  if (!a.json_out.empty()) {
    nlohmann::json j = {{"a", a.a},       {"b", a.b},     {"weights", n},      {"differ", differ},
                        {"max_abs_diff", max_abs}, {"rms_diff", rms}, {"relative_diff", rel}, {"slices", slices}};
    write_file_atomic(a.json_out, j.dump(1) + "\n");
  }
  return 0;
}

CommandRegistrar weights_reg("weights", [](CLI::App& root) -> CommandFn {
  auto a = std::make_shared<WeightsArgs>();
  auto* s = root.add_subcommand("weights", "how far two checkpoints' weights lie apart (max, rms and relative difference)");
  s->add_option("a", a->a, "a checkpoint")->required();
  s->add_option("b", a->b, "another checkpoint of the same architecture")->required();
  s->add_option("--json", a->json_out, "write the figures here, with each tensor's largest difference");
  return [a] { return run_weights(*a); };
});

}  // namespace
}  // namespace sieve::app
