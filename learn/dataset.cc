// Demonstration folders as training data: loading, the vocabulary, BC batches. See dataset.h.
#include "learn/dataset.h"
#include "eval/grid_spec.h"

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "common/files.h"

namespace sieve::learn {

policy::Tokenizer task_tokenizer() {
  std::vector<std::string> all;
  for (const auto& t : sim::all_task_names())
    for (const auto& s : sim::make_task(t)->instructions()) all.push_back(s);
  return policy::Tokenizer::build(all);
}

DemoSet DemoSet::load_dir(const std::string& dirs, bool only_success) {
  std::vector<std::string> files;
  for (const auto& dir : eval::split_list(dirs, ',')) {
    std::vector<std::string> here;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator(dir, ec))
      if (e.path().extension() == ".demo") here.push_back(e.path().string());
    if (ec) throw std::runtime_error("cannot read demonstrations folder '" + dir + "': " + ec.message());
    if (here.empty()) {
      // `sieve demos --weak-from` found no task to record: its summary says so, and the folder
      // adds nothing. Any other folder without demonstrations is a mistake.
      bool none_needed = false;
      try {
        auto s = nlohmann::json::parse(read_file(dir + "/summary.json"));
        none_needed = s.contains("weak_from") && s.contains("tasks") && s["tasks"].empty();
      } catch (const std::exception&) {
      }
      if (none_needed) continue;
      throw std::runtime_error("no .demo files in '" + dir + "' (record them with `sieve demos`)");
    }
    std::sort(here.begin(), here.end());
    files.insert(files.end(), here.begin(), here.end());
  }
  if (files.empty()) throw std::runtime_error("no demonstrations in '" + dirs + "'");
  DemoSet set;
  for (const auto& f : files)
    for (auto& ep : sim::read_demo_file(f)) {
      if (only_success && !ep.success) continue;
      if (ep.image_size <= 0) throw std::runtime_error("'" + f + "' has no images");
      if (set.image_size == 0) set.image_size = ep.image_size;
      if (ep.image_size != set.image_size)
        throw std::runtime_error("'" + f + "' has images of size " + std::to_string(ep.image_size) +
                                 ", others " + std::to_string(set.image_size));
      int id = static_cast<int>(set.episodes.size());
      for (int t = 0; t < ep.length(); ++t) set.samples.push_back({id, t});
      set.episodes.push_back(std::move(ep));
    }
  if (set.samples.empty()) throw std::runtime_error("no usable demonstration steps in '" + dirs + "'");
  return set;
}

void DemoSet::add(std::vector<sim::DemoEpisode> eps) {
  for (auto& ep : eps) {
    if (ep.length() == 0) continue;
    if (image_size == 0) image_size = ep.image_size;
    if (ep.image_size != image_size)
      throw std::runtime_error("episode of " + ep.task + " has images of size " + std::to_string(ep.image_size) +
                               ", the demonstrations " + std::to_string(image_size));
    int id = static_cast<int>(episodes.size());
    for (int t = 0; t < ep.length(); ++t) samples.push_back({id, t});
    episodes.push_back(std::move(ep));
  }
}

std::vector<std::string> demo_tasks(const DemoSet& data) {
  std::vector<std::string> tasks;
  for (const auto& ep : data.episodes)
    if (std::find(tasks.begin(), tasks.end(), ep.task) == tasks.end()) tasks.push_back(ep.task);
  std::sort(tasks.begin(), tasks.end());
  return tasks;
}

std::array<float, 2> demo_preference(const sim::DemoEpisode& e) {
  sim::ExpertParams p{e.expert_speed, e.expert_smoothness};
  float w = static_cast<float>(sim::style_preference(p));
  return {w, 1.0f - w};
}

void shift_image(const uint8_t* in, uint8_t* out, int S, int dx, int dy) {
  for (int y = 0; y < S; ++y) {
    const int sy = std::clamp(y - dy, 0, S - 1);
    for (int x = 0; x < S; ++x) {
      const int sx = std::clamp(x - dx, 0, S - 1);
      std::copy_n(in + (static_cast<size_t>(sy) * S + sx) * 3, 3, out + (static_cast<size_t>(y) * S + x) * 3);
    }
  }
}

BcBatch make_bc_batch(const DemoSet& data, const std::vector<int>& ids, const policy::Tokenizer& tok,
                      const policy::PolicyConfig& cfg, sim::Rng& rng, const BatchDraws& draws) {
  const int shift_pixels = draws.shift_pixels;
  if (cfg.image_size != data.image_size)
    throw std::invalid_argument("policy image size " + std::to_string(cfg.image_size) +
                                " != demonstration image size " + std::to_string(data.image_size));
  const int B = static_cast<int>(ids.size()), S = data.image_size, H = cfg.chunk, A = cfg.action_dim;
  const size_t px = static_cast<size_t>(S) * S * 3;
  BcBatch out;
  auto& b = out.batch;
  b.batch = B;
  b.images_u8.resize(static_cast<size_t>(B) * 2 * px);
  b.tokens.resize(B);
  b.state.resize(static_cast<size_t>(B) * cfg.state_dim);
  b.pref.resize(static_cast<size_t>(B) * cfg.pref_dim);
  b.prune.resize(B);
  out.target.assign(static_cast<size_t>(B) * H * A, 0.f);
  out.mask.assign(static_cast<size_t>(B) * H * A, 0.f);
  constexpr int G = policy::PolicyConfig::kGoalDim;
  out.goal.assign(static_cast<size_t>(B) * G, 0.f);
  out.goal_mask.assign(B, 0.f);
  for (int i = 0; i < B; ++i) {
    const auto& ref = data.samples.at(ids[i]);
    const auto& ep = data.episodes[ref.episode];
    const int t = ref.t;
    const uint8_t* views[2] = {ep.front.data() + t * px, ep.wrist.data() + t * px};
    for (int v = 0; v < 2; ++v) {
      uint8_t* dst = b.images_u8.data() + (2 * i + v) * px;
      if (shift_pixels > 0) {
        const int span = 2 * shift_pixels + 1;
        const int dx = static_cast<int>(rng() % span) - shift_pixels, dy = static_cast<int>(rng() % span) - shift_pixels;
        shift_image(views[v], dst, S, dx, dy);
      } else {
        std::copy_n(views[v], px, dst);
      }
    }
    b.tokens[i] = tok.encode(ep.instruction, cfg.max_instr_len);
    const bool drop_state = draws.state_dropout > 0 && sim::uniform(rng, 0.0, 1.0) < draws.state_dropout;
    for (int k = 0; k < cfg.state_dim; ++k) b.state[i * cfg.state_dim + k] = drop_state ? 0.f : ep.state[4 * t + k];
    for (int k = 0; k < G; ++k) out.goal[G * i + k] = ep.state[4 * (ep.length() - 1) + k];
    // a goal only where the trace reaches the success (not a failure, nor an opening alone)
    out.goal_mask[i] = ep.success && !ep.step_success.empty() && ep.step_success.back() ? 1.f : 0.f;
    std::array<float, 2> w = demo_preference(ep);
    if (draws.random_preference) {
      const float u = static_cast<float>(sim::uniform(rng, 0.0, 1.0));
      w = {u, 1.0f - u};
    }
    b.pref[i * cfg.pref_dim + 0] = w[0];
    b.pref[i * cfg.pref_dim + 1] = w[1];
    auto& pc = b.prune[i];
    pc.keep_ratio = sim::uniform(rng, draws.keep_lo, draws.keep_hi);
    pc.noise = draws.noise_sigma > 0;
    pc.sigma = draws.noise_sigma;
    pc.seed = rng();
    for (int h = 0; h < H; ++h) {
      if (t + h >= ep.length()) break;
      for (int k = 0; k < A; ++k) {
        float a = ep.action[4 * (t + h) + k];
        out.target[(static_cast<size_t>(i) * H + h) * A + k] = std::clamp(a, -0.98f, 0.98f);
        out.mask[(static_cast<size_t>(i) * H + h) * A + k] = 1.f;
      }
    }
  }
  return out;
}

BcBatch bc_rows(const BcBatch& b, int b0, int b1) {
  const size_t width = b.target.size() / static_cast<size_t>(std::max(1, b.batch.batch));
  BcBatch out;
  out.batch = policy::slice_batch(b.batch, b0, b1);
  out.target.assign(b.target.begin() + b0 * width, b.target.begin() + b1 * width);
  out.mask.assign(b.mask.begin() + b0 * width, b.mask.begin() + b1 * width);
  constexpr int G = policy::PolicyConfig::kGoalDim;
  out.goal.assign(b.goal.begin() + G * b0, b.goal.begin() + G * b1);
  out.goal_mask.assign(b.goal_mask.begin() + b0, b.goal_mask.begin() + b1);
  return out;
}

}  // namespace sieve::learn
