// DAgger rounds for stage I: the policy's own rollouts, relabelled by the expert. See dagger.h.
#include "learn/dagger.h"

#include <algorithm>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>

#include "eval/controller.h"
#include "eval/threads.h"
#include "sim/runner.h"
#include "sim/task.h"

namespace sieve::learn {
namespace {

// The labels of the episodes in flight, by (task, seed): written by the worker that runs the
// episode, taken by the runner's serialised on_episode callback once it has finished.
struct LabelBook {
  std::mutex mu;
  std::map<std::pair<std::string, uint64_t>, std::shared_ptr<std::vector<sim::Action>>> open;
};

class DaggerController : public sim::Controller {
 public:
  DaggerController(const policy::Policy& p, const policy::Tokenizer& tok, const DaggerRound& r, LabelBook& book)
      : inner_(p, tok, eval::PolicyRunConfig{}), round_(r), book_(book) {}

  void begin(sim::Env& env, const sim::EpisodeSpec& spec) override {
    style_ = spec.expert;
    sim::Rng rng(spec.seed * 2654435761ull + 11);
    eval::PolicyRunConfig rc;
    float w = static_cast<float>(sim::style_preference(spec.expert));
    rc.preference = {w, 1.0f - w};
    rc.keep_ratio = sim::uniform(rng, round_.keep_lo, round_.keep_hi + 1e-12);
    rc.exec_steps = round_.exec_steps;
    inner_.set_config(rc);
    inner_.begin(env, spec);
    mix_ = sim::Rng(spec.seed * 40503ull + 3);
    labels_ = std::make_shared<std::vector<sim::Action>>();
    std::lock_guard<std::mutex> lock(book_.mu);
    book_.open[{spec.task, spec.seed}] = labels_;
  }

  sim::Action act(sim::Env& env, const sim::Observation& obs) override {
    sim::Action label = env.expert_action(style_);
    sim::Action own = inner_.act(env, obs);  // keeps the policy's chunk queue moving
    labels_->push_back(label);
    return sim::uniform(mix_, 0.0, 1.0) < round_.beta ? label : own;
  }

 private:
  eval::SingleThreadOmp one_thread_;  // made on the worker thread by the runner's factory
  eval::PolicyController inner_;
  const DaggerRound& round_;
  LabelBook& book_;
  sim::ExpertParams style_;
  sim::Rng mix_;
  std::shared_ptr<std::vector<sim::Action>> labels_;
};

}  // namespace

std::vector<sim::DemoEpisode> collect_dagger(const policy::Policy& pol, const policy::Tokenizer& tok,
                                             const DaggerRound& round,
                                             const std::function<void(bool)>& on_episode) {
  if (round.tasks.empty() || round.episodes_per_task < 1)
    throw std::invalid_argument("dagger: need tasks and episodes_per_task >= 1");
  if (!(round.beta >= 0 && round.beta <= 1)) throw std::invalid_argument("dagger: beta must lie in [0, 1]");
  std::vector<sim::EpisodeSpec> specs;
  for (size_t t = 0; t < round.tasks.size(); ++t)
    for (int i = 0; i < round.episodes_per_task; ++i) {
      sim::EpisodeSpec s;
      s.task = round.tasks[t];
      s.seed = round.seed + t * 1000 + static_cast<uint64_t>(i);
      s.train_randomize = true;
      sim::Rng knob(s.seed * 7919 + 17);
      s.expert = sim::expert_style(sim::uniform(knob, 0.0, 1.0));
      specs.push_back(s);
    }
  LabelBook book;
  std::vector<sim::DemoEpisode> out(specs.size());
  std::map<std::pair<std::string, uint64_t>, size_t> index;
  for (size_t i = 0; i < specs.size(); ++i) index[{specs[i].task, specs[i].seed}] = i;
  sim::RunOptions opt;
  opt.workers = round.workers;
  opt.image_size = pol.config().image_size;
  opt.record = true;
  opt.on_episode = [&](sim::EpisodeResult& r) {
    std::shared_ptr<std::vector<sim::Action>> labels;
    {
      std::lock_guard<std::mutex> lock(book.mu);
      auto it = book.open.find({r.spec.task, r.spec.seed});
      if (it == book.open.end()) throw std::logic_error("dagger: episode without labels");
      labels = it->second;
      book.open.erase(it);
    }
    if (static_cast<int>(labels->size()) != r.length)
      throw std::logic_error("dagger: " + std::to_string(labels->size()) + " labels for " +
                             std::to_string(r.length) + " steps");
    auto& tr = r.trace;
    for (size_t t = 0; t < labels->size(); ++t)
      for (int k = 0; k < 4; ++k) tr.action[t * 4 + k] = std::min(1.f, std::max(-1.f, (*labels)[t][k]));
    out[index.at({r.spec.task, r.spec.seed})] = std::move(tr);
    if (on_episode) on_episode(r.success);
  };
  sim::run_episodes(specs, [&] { return std::make_unique<DaggerController>(pol, tok, round, book); }, opt);
  return out;
}

}  // namespace sieve::learn
