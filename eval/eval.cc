// The evaluation grid: cells, episodes on workers, summary, fronts and reports. See eval.h.
#include "eval/eval.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <map>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "common/binio.h"
#include "common/files.h"
#include "common/progress.h"
#include "common/ranks.h"
#include "common/worker_pool.h"
#include "eval/episode_workers.h"
#include "eval/metrics.h"
#include "eval/remote_policy.h"
#include "eval/threads.h"
#include "policy/checkpoint.h"
#include "sim/task.h"

namespace sieve::eval {

void EvalGrid::validate() const {
  if (tasks.empty()) throw std::invalid_argument("evaluation grid has no tasks");
  if (perturbations.empty() || keep_ratios.empty() || preferences.empty())
    throw std::invalid_argument("evaluation grid needs at least one perturbation, keep ratio and preference");
  if (episodes < 1) throw std::invalid_argument("episodes per cell must be >= 1");
  if (workers < 1) throw std::invalid_argument("workers must be >= 1");
  if (exec_steps < 1) throw std::invalid_argument("actions executed per chunk (exec) must be >= 1");
  for (double k : keep_ratios)
    if (!(k > 0 && k <= 1)) throw std::invalid_argument("keep ratios must lie in (0, 1]");
  for (const auto& p : preferences)
    if (!(p.w[0] >= 0 && p.w[1] >= 0 && std::fabs(p.w[0] + p.w[1] - 1) < 1e-3))
      throw std::invalid_argument("preference '" + p.label + "' must be two non-negative weights summing to 1");
  for (const auto& t : tasks) sim::make_task(t);  // throws for unknown names
}

size_t EvalGrid::total_episodes() const {
  return tasks.size() * perturbations.size() * keep_ratios.size() * preferences.size() *
         static_cast<size_t>(episodes);
}

std::vector<EvalCell> grid_cells(const EvalGrid& g) {
  std::vector<EvalCell> cells;
  for (const auto& t : g.tasks)
    for (const auto& p : g.perturbations)
      for (double k : g.keep_ratios)
        for (const auto& w : g.preferences) {
          EvalCell c;
          c.task = t;
          c.perturbation = p.to_string();
          c.keep_ratio = k;
          c.preference = w;
          cells.push_back(c);
        }
  return cells;
}

// The steps between neighbouring preferences, paired on episode index (the same seed); eps sorted
// by (cell, episode), so the sums are the same bits for any schedule.
static std::vector<PreferenceStep> paired_steps(const EvalGrid& g, const std::vector<EvalCell>& cells,
                                                const std::vector<EvalEpisode>& eps) {
  const size_t np = g.preferences.size();
  if (np < 2 || cells.empty()) return {};
  std::vector<std::vector<const EvalEpisode*>> by_cell(cells.size(), std::vector<const EvalEpisode*>(g.episodes, nullptr));
  for (const auto& e : eps)
    if (!e.policy_error && e.episode >= 0 && e.episode < g.episodes) by_cell.at(e.cell)[e.episode] = &e;
  const size_t fronts_per_task = cells.size() / np / g.tasks.size();
  std::vector<PreferenceStep> steps(fronts_per_task * (np - 1));
  std::vector<std::array<double, 2>> var_sum(steps.size(), {0.0, 0.0});
  for (size_t i = 0; i < cells.size(); i += np) {
    const size_t f = (i / np) % fronts_per_task;
    for (size_t j = 0; j + 1 < np; ++j) {
      PreferenceStep& s = steps[f * (np - 1) + j];
      s.perturbation = cells[i].perturbation;
      s.keep_ratio = cells[i].keep_ratio;
      s.from = cells[i + j].preference.label;
      s.to = cells[i + j + 1].preference.label;
      std::vector<std::array<double, 2>> d;
      for (int k = 0; k < g.episodes; ++k)
        if (const EvalEpisode *a = by_cell[i + j][k], *b = by_cell[i + j + 1][k]; a && b)
          d.push_back({b->returns[0] - a->returns[0], b->returns[1] - a->returns[1]});
      if (d.empty()) continue;
      const double n = static_cast<double>(d.size());
      for (int o = 0; o < 2; ++o) {
        double m = 0, v = 0;
        for (const auto& x : d) m += x[o] / n;
        for (const auto& x : d) v += (x[o] - m) * (x[o] - m);
        s.mean[o] += m;
        var_sum[f * (np - 1) + j][o] += d.size() > 1 ? v / (n - 1) / n : 0.0;
      }
      s.pairs += static_cast<int>(d.size());
      s.tasks++;
    }
  }
  for (size_t k = 0; k < steps.size(); ++k)
    for (int o = 0; o < 2; ++o)
      if (steps[k].tasks > 0) {
        steps[k].mean[o] /= steps[k].tasks;
        steps[k].se[o] = std::sqrt(var_sum[k][o]) / steps[k].tasks;
      }
  return steps;
}

EvalReport summarize(const EvalGrid& g, const std::vector<EvalEpisode>& eps_in) {
  // Sum in (cell, episode) order, not in the order the workers finished, so that the means
  // are the same bits for any worker count and schedule.
  std::vector<EvalEpisode> eps = eps_in;
  std::sort(eps.begin(), eps.end(), [](const EvalEpisode& a, const EvalEpisode& b) {
    return a.cell != b.cell ? a.cell < b.cell : a.episode < b.episode;
  });
  EvalReport r;
  r.cells = grid_cells(g);
  std::vector<double> len(r.cells.size(), 0), kept(r.cells.size(), 0);
  for (const auto& e : eps) {
    auto& c = r.cells.at(e.cell);
    if (e.policy_error) {
      c.policy_errors++;
      continue;
    }
    c.episodes++;
    c.successes += e.success;
    if (!e.success) c.failed_seeds.push_back(g.seed + static_cast<uint64_t>(e.episode));
    c.returns[0] += e.returns[0];
    c.returns[1] += e.returns[1];
    len[e.cell] += e.length;
    kept[e.cell] += e.mean_kept;
  }
  for (size_t i = 0; i < r.cells.size(); ++i) {
    auto& c = r.cells[i];
    if (c.episodes > 0) {
      c.success_rate = static_cast<double>(c.successes) / c.episodes;
      c.returns[0] /= c.episodes;
      c.returns[1] /= c.episodes;
      c.mean_length = len[i] / c.episodes;
      c.mean_kept_tokens = kept[i] / c.episodes;
    }
    c.ci95 = wilson95(c.successes, c.episodes);
    std::sort(c.failed_seeds.begin(), c.failed_seeds.end());
  }
  for (const auto& e : eps)  // second pass: the spread about each cell's mean
    if (!e.policy_error)
      for (int k = 0; k < 2; ++k) {
        const double d = e.returns[k] - r.cells[e.cell].returns[k];
        r.cells[e.cell].returns_sd[k] += d * d;
      }
  for (auto& c : r.cells)
    for (int k = 0; k < 2; ++k) c.returns_sd[k] = c.episodes > 1 ? std::sqrt(c.returns_sd[k] / (c.episodes - 1)) : 0.0;
  // Fronts: cells that differ only in preference.
  const size_t np = g.preferences.size();
  r.steps = paired_steps(g, r.cells, eps);
  for (size_t i = 0; i < r.cells.size(); i += np) {
    EvalFront f;
    f.task = r.cells[i].task;
    f.perturbation = r.cells[i].perturbation;
    f.keep_ratio = r.cells[i].keep_ratio;
    for (size_t j = 0; j < np; ++j) {
      const auto& c = r.cells[i + j];
      if (c.episodes == 0) continue;
      f.points.push_back(c.returns);
      f.labels.push_back(c.preference.label);
    }
    score_front(f);
    r.fronts.push_back(f);
  }
  return r;
}

void score_front(EvalFront& f) {
  std::vector<Point> pts;
  for (const auto& p : f.points) pts.push_back({p[0], p[1]});
  f.hypervolume = f.expected_utility = 0;
  if (pts.empty()) return;
  auto front = pareto_filter(pts);
  f.hypervolume = hypervolume({kHvReference[0], kHvReference[1]}, front);
  static const auto weights = equally_spaced_weights(2, 50);
  f.expected_utility = expected_utility(front, weights);
}

std::vector<EvalFront> join_fronts(const std::vector<std::pair<std::string, nlohmann::json>>& reports) {
  std::vector<EvalFront> out;
  std::map<std::tuple<std::string, std::string, double>, size_t> index;
  for (const auto& [name, rep] : reports) {
    if (!rep.is_object() || !rep.contains("cells") || !rep["cells"].is_array())
      throw std::invalid_argument(name + ": not an evaluation report (no \"cells\" array)");
    for (const auto& c : rep["cells"]) {
      try {
        if (c.at("episodes").get<int>() == 0) continue;
        auto key = std::make_tuple(c.at("task").get<std::string>(), c.at("perturbation").get<std::string>(),
                                   c.at("keep_ratio").get<double>());
        auto [it, fresh] = index.emplace(key, out.size());
        if (fresh) {
          out.emplace_back();
          std::tie(out.back().task, out.back().perturbation, out.back().keep_ratio) = key;
        }
        const auto& ret = c.at("returns");
        out[it->second].points.push_back({ret.at("efficiency").get<double>(), ret.at("safety").get<double>()});
        out[it->second].labels.push_back(name + ":" + c.at("preference").at("label").get<std::string>());
      } catch (const nlohmann::json::exception& e) {
        throw std::invalid_argument(name + ": bad evaluation cell (" + e.what() + ")");
      }
    }
  }
  for (auto& f : out) score_front(f);
  return out;
}

namespace {

constexpr char kEpisodesMagic[9] = "SIEVEEPS";

// The episodes every rank ran, joined: `all` holds the `n_done` episodes finished before this
// run, then this rank's new ones; the result holds those and every other rank's new ones.
std::vector<EvalEpisode> join_ranks(std::vector<EvalEpisode> all, size_t n_done) {
  if (ranks::size() == 1) return all;
  BinaryWriter w(kEpisodesMagic, 2);
  w.put<uint64_t>(all.size() - n_done);
  for (size_t i = n_done; i < all.size(); ++i) {
    const EvalEpisode& e = all[i];
    w.put<uint64_t>(e.cell);
    w.put<int32_t>(e.episode);
    w.put<uint8_t>(e.success ? 1 : 0);
    w.put<int32_t>(e.length);
    w.put(e.returns);
    w.put<double>(e.mean_kept);
    w.put<uint8_t>(e.policy_error ? 1 : 0);
    w.put_string(e.error);
  }
  all.resize(n_done);
  const auto parts = ranks::all_gather(w.finish());
  for (size_t r = 0; r < parts.size(); ++r) {
    BinaryReader rd(parts[r], kEpisodesMagic, 2, "rank " + std::to_string(r) + "'s episodes");
    const uint64_t n = rd.get<uint64_t>();
    for (uint64_t i = 0; i < n; ++i) {
      EvalEpisode e{};
      e.cell = rd.get<uint64_t>();
      e.episode = rd.get<int32_t>();
      e.success = rd.get<uint8_t>() != 0;
      e.length = rd.get<int32_t>();
      e.returns = rd.get<std::array<double, 2>>();
      e.mean_kept = rd.get<double>();
      e.policy_error = rd.get<uint8_t>() != 0;
      e.error = rd.get_string();
      all.push_back(e);
    }
  }
  return all;
}

}  // namespace

namespace {

// The grid's episodes still to run on this rank: their indices (cell * episodes + episode)
// and their jobs.
struct Todo {
  std::vector<size_t> index;
  std::vector<EpisodeJob> jobs;
  std::vector<EvalCell> cells;
};

// The jobs of t.index's episodes.
void fill_jobs(const EvalGrid& g, Todo& t) {
  for (size_t idx : t.index) {
    const auto& c = t.cells[idx / g.episodes];
    EpisodeJob j;
    j.task = c.task;
    j.perturbation = c.perturbation;
    j.keep_ratio = c.keep_ratio;
    j.preference = c.preference.w;
    j.exec_steps = g.exec_steps;
    j.ranking = g.ranking;
    j.seed = g.seed + static_cast<uint64_t>(idx % g.episodes);
    t.jobs.push_back(std::move(j));
  }
}

Todo episodes_to_run(const EvalGrid& g, const std::vector<EvalEpisode>& done) {
  Todo t;
  t.cells = grid_cells(g);
  std::vector<char> finished(t.cells.size() * g.episodes, 0);
  for (const auto& e : done)
    if (e.cell < t.cells.size() && e.episode >= 0 && e.episode < g.episodes)
      finished[e.cell * g.episodes + e.episode] = 1;
  // Under mpirun each rank runs the episodes dealt to it (index % ranks) and the ranks join
  // their episodes at the end; summarize() orders them, so the report is a 1-process run's.
  for (size_t i = 0; i < finished.size(); ++i)
    if (!finished[i] && ranks::mine(i)) t.index.push_back(i);
  fill_jobs(g, t);
  return t;
}

// The episodes `indices` of g, in that order.
Todo episodes_listed(const EvalGrid& g, const std::vector<size_t>& indices) {
  Todo t;
  t.cells = grid_cells(g);
  for (size_t i : indices)
    if (i >= t.cells.size() * static_cast<size_t>(g.episodes))
      throw std::invalid_argument("episode index " + std::to_string(i) + " is outside the grid");
  t.index = indices;
  fill_jobs(g, t);
  return t;
}

EvalEpisode episode_of(const EvalGrid& g, const Todo& t, size_t n, const EpisodeOutcome& o) {
  const size_t idx = t.index[n];
  EvalEpisode e;
  e.cell = idx / g.episodes;
  e.episode = static_cast<int>(idx % g.episodes);
  e.success = o.success;
  e.length = o.length;
  e.returns = o.returns;
  e.mean_kept = o.mean_kept;
  e.policy_error = o.policy_error;
  e.error = o.error;
  return e;
}

// One worker thread's episode function: runs job n (recording into rec when given).
using ThreadEpisode = std::function<EpisodeOutcome(size_t n, EpisodeRecorder* rec)>;

// Runs the todo's episodes on nw threads, each with the episode function make() builds on
// it, appending to `all`. max_errors > 0 stops the run with std::runtime_error after that
// many policy errors in a row (in the order episodes finish).
void run_on_threads(int nw, const EvalGrid& g, const Todo& t, const std::function<ThreadEpisode()>& make,
                    std::vector<EvalEpisode>& all, const std::function<void(const EvalEpisode&)>& on_episode,
                    const std::function<bool()>& should_stop, const RecorderFactory& record, int max_errors) {
  std::mutex mu;
  std::atomic<size_t> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;
  int in_a_row = 0;
  auto worker = [&] {
    try {
      SingleThreadOmp one_thread;
      ThreadEpisode run = make();
      while (!stop) {
        if (should_stop && should_stop()) {
          stop = true;
          break;
        }
        size_t n = next++;
        if (n >= t.index.size()) break;
        const size_t idx = t.index[n];
        std::unique_ptr<EpisodeRecorder> rec;
        if (record) rec = record(idx / g.episodes, static_cast<int>(idx % g.episodes));
        const EvalEpisode e = episode_of(g, t, n, run(n, rec.get()));
        if (rec) rec->finish(e);
        std::lock_guard<std::mutex> lock(mu);
        all.push_back(e);
        if (on_episode) on_episode(e);
        in_a_row = e.policy_error ? in_a_row + 1 : 0;
        if (max_errors > 0 && in_a_row >= max_errors && !error) {
          error = std::make_exception_ptr(std::runtime_error(
              "the policy failed " + std::to_string(in_a_row) + " episodes in a row; the last error: " + e.error));
          stop = true;
        }
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu);
      if (!error) error = std::current_exception();
      stop = true;
    }
  };
  run_workers(nw, worker);  // worker catches its own errors into `error`
  if (error) std::rethrow_exception(error);
}

// run_on_threads' episode functions for the local policy: an EpisodeRunner per thread.
std::function<ThreadEpisode()> local_episodes(const policy::Policy& policy, const policy::Tokenizer& tok,
                                              const Todo& t) {
  return [&policy, &tok, &t]() -> ThreadEpisode {
    auto runner = std::make_shared<EpisodeRunner>(policy, tok);
    return [runner, &t](size_t n, EpisodeRecorder* rec) { return runner->run(t.jobs[n], rec); };
  };
}

// The remote policy's episodes of t on nw threads (evaluate_remote, run_remote_episodes).
void run_remote_todo(const RemotePolicy& p, const RemoteInfo& info, const EvalGrid& g, const Todo& t, int nw,
                     RemoteStats& stats, std::vector<EvalEpisode>& all,
                     const std::function<void(const EvalEpisode&)>& on_episode,
                     const std::function<bool()>& should_stop, const RecorderFactory& record, int max_errors) {
  if (info.chunk > 0 && g.exec_steps > info.chunk)
    throw std::invalid_argument("actions executed per chunk (exec) must be at most the remote's chunk, " +
                                std::to_string(info.chunk));
  run_on_threads(nw, g, t, [&]() -> ThreadEpisode {
    auto runner = std::make_shared<RemoteEpisodeRunner>(p, info, stats);
    return [runner, &t, &g](size_t n, EpisodeRecorder* rec) {
      return runner->run(t.jobs[n], t.cells[t.index[n] / g.episodes].preference.label, rec);
    };
  }, all, on_episode, should_stop, record, max_errors);
}

}  // namespace

EvalReport evaluate(const policy::Policy& policy, const policy::Tokenizer& tok, const EvalGrid& g,
                    const std::vector<EvalEpisode>& done,
                    const std::function<void(const EvalEpisode&)>& on_episode,
                    const std::function<bool()>& should_stop, const RecorderFactory& record) {
  g.validate();
  if (g.exec_steps > policy.config().chunk)
    throw std::invalid_argument("actions executed per chunk (exec) must be at most the chunk, " +
                                std::to_string(policy.config().chunk));
  const Todo t = episodes_to_run(g, done);
  std::vector<EvalEpisode> all = done;
  const int nw = std::max(1, std::min<int>(g.workers, static_cast<int>(t.index.size())));
  // Several workers and no per-step recorder (videos read the Env in this process): episode
  // worker processes, each with its own GL; otherwise threads.
  if (nw > 1 && !record && worker_processes_enabled()) {
    PolicyFile ck(policy, tok);
    run_in_worker_processes(ck.path(), t.jobs, nw, [&](size_t n, const EpisodeOutcome& o) {
      all.push_back(episode_of(g, t, n, o));
      if (on_episode) on_episode(all.back());
    }, should_stop);
    return summarize(g, join_ranks(std::move(all), done.size()));
  }
  run_on_threads(nw, g, t, local_episodes(policy, tok, t), all, on_episode, should_stop, record, 0);
  return summarize(g, join_ranks(std::move(all), done.size()));
}

struct EpisodeExecutor::Impl {
  const policy::Policy& policy;
  const policy::Tokenizer& tok;
  int workers;
  std::unique_ptr<PolicyFile> file;  // made when worker processes first run
  std::unique_ptr<WorkerPool> pool;
};

EpisodeExecutor::EpisodeExecutor(const policy::Policy& policy, const policy::Tokenizer& tok, int workers)
    : impl_(new Impl{policy, tok, std::max(1, workers), nullptr, nullptr}) {}

EpisodeExecutor::~EpisodeExecutor() = default;

void EpisodeExecutor::run(const EvalGrid& g, const std::vector<size_t>& indices,
                          const std::function<void(const EvalEpisode&)>& on_episode,
                          const std::function<bool()>& should_stop, const RecorderFactory& record) {
  g.validate();
  Impl& m = *impl_;
  if (g.exec_steps > m.policy.config().chunk)
    throw std::invalid_argument("actions executed per chunk (exec) must be at most the chunk, " +
                                std::to_string(m.policy.config().chunk));
  const Todo t = episodes_listed(g, indices);
  if (t.index.empty()) return;
  const int nw = std::max(1, std::min<int>(m.workers, static_cast<int>(t.index.size())));
  if (!record && worker_processes_enabled()) {
    if (!m.file) m.file = std::make_unique<PolicyFile>(m.policy, m.tok);
    if (!m.pool) m.pool = std::make_unique<WorkerPool>(m.workers);
    run_in_worker_processes(*m.pool, m.file->path(), t.jobs, [&](size_t n, const EpisodeOutcome& o) {
      if (on_episode) on_episode(episode_of(g, t, n, o));
    }, should_stop);
    return;
  }
  std::vector<EvalEpisode> all;
  run_on_threads(nw, g, t, local_episodes(m.policy, m.tok, t), all, on_episode, should_stop, record, 0);
}

EvalReport evaluate_remote(const RemotePolicy& p, const EvalGrid& g, const std::vector<EvalEpisode>& done,
                           const std::function<void(const EvalEpisode&)>& on_episode,
                           const std::function<bool()>& should_stop, const RecorderFactory& record) {
  g.validate();
  p.validate();
  const RemoteInfo info = probe_remote(p);
  const Todo t = episodes_to_run(g, done);
  std::vector<EvalEpisode> all = done;
  const int nw = std::max(1, std::min<int>(g.workers, static_cast<int>(t.index.size())));
  RemoteStats stats;
  const auto t0 = std::chrono::steady_clock::now();
  run_remote_todo(p, info, g, t, nw, stats, all, on_episode, should_stop, record, p.max_consecutive_errors);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EvalReport rep = summarize(g, join_ranks(std::move(all), done.size()));
  rep.policy = describe_remote(p);
  if (!info.model.empty()) rep.policy["model"] = info.model;
  rep.policy["calls"] = {{"decisions", stats.calls.load()},
                         {"retries", stats.retries.load()},
                         {"failed", stats.failures.load()},
                         {"seconds", seconds},
                         {"decisions_per_s", seconds > 0 ? stats.calls.load() / seconds : 0.0},
                         {"mean_call_ms", stats.calls ? stats.call_us.load() / 1e3 / stats.calls.load() : 0.0},
                         {"workers", nw}};
  return rep;
}

void run_remote_episodes(const RemotePolicy& p, const RemoteInfo& info, const EvalGrid& g,
                         const std::vector<size_t>& indices, const std::function<void(const EvalEpisode&)>& on_episode,
                         const std::function<bool()>& should_stop, const RecorderFactory& record) {
  g.validate();
  p.validate();
  const Todo t = episodes_listed(g, indices);
  if (t.index.empty()) return;
  const int nw = std::max(1, std::min<int>(g.workers, static_cast<int>(t.index.size())));
  RemoteStats stats;
  std::vector<EvalEpisode> all;
  run_remote_todo(p, info, g, t, nw, stats, all, on_episode, should_stop, record, 0);
}

EvalReport evaluate_to_json(const policy::Policy& policy, const policy::Tokenizer& tok, const EvalGrid& g,
                            const std::string& json_path, bool quiet) {
  Progress bar("eval", static_cast<long>(ranks::share(g.total_episodes())), quiet || !ranks::root());
  auto rep = evaluate(policy, tok, g, {}, [&](const EvalEpisode&) { bar.tick(); });
  bar.finish();
  if (ranks::root()) write_file_atomic(json_path, rep.to_json().dump(2) + "\n");
  return rep;
}

// The suite a task belongs to ("mw8", "goal"), so that readers of the JSON can total by suite.
static std::string suite_of(const std::string& task) {
  for (const auto& s : sim::suite_names()) {
    const auto& names = sim::task_names(s);
    if (std::find(names.begin(), names.end(), task) != names.end()) return s;
  }
  return "";
}

nlohmann::json EvalReport::to_json() const {
  nlohmann::json j;
  j["cells"] = nlohmann::json::array();
  for (const auto& c : cells)
    j["cells"].push_back({{"task", c.task},
                          {"suite", suite_of(c.task)},
                          {"perturbation", c.perturbation},
                          {"keep_ratio", c.keep_ratio},
                          {"preference", {{"label", c.preference.label}, {"weights", c.preference.w}}},
                          {"episodes", c.episodes},
                          {"successes", c.successes},
                          {"success_rate", c.success_rate},
                          {"ci95", {c.ci95.first, c.ci95.second}},
                          {"returns", {{"efficiency", c.returns[0]}, {"safety", c.returns[1]}}},
                          {"returns_sd", {{"efficiency", c.returns_sd[0]}, {"safety", c.returns_sd[1]}}},
                          {"mean_length", c.mean_length},
                          {"mean_kept_tokens", c.mean_kept_tokens},
                          {"policy_errors", c.policy_errors},
                          {"failed_seeds", c.failed_seeds}});
  j["fronts"] = nlohmann::json::array();
  for (const auto& f : fronts) {
    nlohmann::json pts = nlohmann::json::array();
    for (size_t i = 0; i < f.points.size(); ++i)
      pts.push_back({{"preference", f.labels[i]}, {"efficiency", f.points[i][0]}, {"safety", f.points[i][1]}});
    j["fronts"].push_back({{"task", f.task},
                           {"perturbation", f.perturbation},
                           {"keep_ratio", f.keep_ratio},
                           {"points", pts},
                           {"hypervolume", f.hypervolume},
                           {"expected_utility", f.expected_utility}});
  }
  for (const auto& s : steps)  // only with two preferences or more: one-preference reports keep their bytes
    j["preference_steps"].push_back({{"perturbation", s.perturbation},
                                     {"keep_ratio", s.keep_ratio},
                                     {"from", s.from},
                                     {"to", s.to},
                                     {"pairs", s.pairs},
                                     {"tasks", s.tasks},
                                     {"efficiency", {{"mean", s.mean[0]}, {"se", s.se[0]}}},
                                     {"safety", {{"mean", s.mean[1]}, {"se", s.se[1]}}}});
  j["policy_errors"] = policy_errors();
  if (!policy.is_null()) j["policy"] = policy;
  j["hypervolume_reference"] = kHvReference;
  j["expected_utility_weights"] = "50 equally spaced weights (1,0) .. (0,1)";
  return j;
}

int EvalReport::policy_errors() const {
  int n = 0;
  for (const auto& c : cells) n += c.policy_errors;
  return n;
}

std::string EvalReport::markdown() const {
  std::ostringstream o;
  if (policy.is_object())
    o << "Policy: " << policy.value("url", "") << " (" << policy.value("protocol", "") << " protocol"
      << (policy.contains("model") ? ", " + policy["model"].get<std::string>() : "") << ")\n\n";
  if (const int errors = policy_errors())
    o << "**" << errors << " episode(s) ended with a policy error** (the remote's call failed after its retries); "
      << "they are not counted in the success rates below, and the \"errors\" column counts them.\n\n";
  // Table 1 (PARL-VLA shape): success per task, columns = perturbation x keep ratio, averaged
  // over preferences.
  std::vector<std::pair<std::string, double>> cols;
  std::vector<std::string> tasks;
  std::map<std::tuple<std::string, std::string, double>, std::pair<int, int>> agg;
  std::map<std::pair<std::string, double>, int> col_errors;
  const bool errors = policy_errors() > 0;
  for (const auto& c : cells) {
    col_errors[{c.perturbation, c.keep_ratio}] += c.policy_errors;
    std::pair<std::string, double> col{c.perturbation, c.keep_ratio};
    if (std::find(cols.begin(), cols.end(), col) == cols.end()) cols.push_back(col);
    if (std::find(tasks.begin(), tasks.end(), c.task) == tasks.end()) tasks.push_back(c.task);
    auto& a = agg[{c.task, c.perturbation, c.keep_ratio}];
    a.first += c.successes;
    a.second += c.episodes;
  }
  char buf[128];
  o << "### Success rate (%) by perturbation and keep ratio, with 95% Wilson intervals\n\n| task |";
  for (auto& c : cols) {
    std::snprintf(buf, sizeof buf, " %s ρ=%.2f |", c.first.c_str(), c.second);
    o << buf;
  }
  o << "\n|---|";
  for (size_t i = 0; i < cols.size(); ++i) o << "---|";
  o << "\n";
  std::vector<std::pair<int, int>> col_tot(cols.size(), {0, 0});
  for (auto& t : tasks) {
    o << "| " << t << " |";
    for (size_t i = 0; i < cols.size(); ++i) {
      auto a = agg[{t, cols[i].first, cols[i].second}];
      col_tot[i].first += a.first;
      col_tot[i].second += a.second;
      auto ci = wilson95(a.first, a.second);
      std::snprintf(buf, sizeof buf, " %.1f [%.0f, %.0f] |", a.second ? 100.0 * a.first / a.second : 0.0,
                    100 * ci.first, 100 * ci.second);
      o << buf;
    }
    o << "\n";
  }
  o << "| **average** |";
  for (size_t i = 0; i < col_tot.size(); ++i) {
    const auto& t = col_tot[i];
    std::snprintf(buf, sizeof buf, " **%.1f** (%d/%d) |", t.second ? 100.0 * t.first / t.second : 0.0,
                  t.first, t.second);
    o << buf;
  }
  o << "\n";
  if (errors) {
    o << "| policy errors |";
    for (const auto& c : cols) o << " " << col_errors[c] << " |";
    o << "\n";
  }
  o << "\n";
  // Table 2 (MO-VLA shape): per front, each preference's success and returns, HV and EU.
  o << "### Preferences: success, mean returns (efficiency, safety), hypervolume (ref ("
    << kHvReference[0] << ", " << kHvReference[1] << ")) and expected utility\n\n";
  o << "| task | perturbation | ρ | preference | success % | R_eff | R_safe |" << (errors ? " errors |" : "")
    << "\n|---|---|---|---|---|---|---|" << (errors ? "---|" : "") << "\n";
  for (const auto& c : cells) {
    std::snprintf(buf, sizeof buf, " %.2f | %s | %.1f | %.2f | %.2f |", c.keep_ratio,
                  c.preference.label.c_str(), 100 * c.success_rate, c.returns[0], c.returns[1]);
    o << "| " << c.task << " | " << c.perturbation << " |" << buf;
    if (errors) o << " " << c.policy_errors << " |";
    o << "\n";
  }
  o << "\n| task | perturbation | ρ | hypervolume | expected utility |\n|---|---|---|---|---|\n";
  for (const auto& f : fronts) {
    std::snprintf(buf, sizeof buf, " %.2f | %.1f | %.3f |", f.keep_ratio, f.hypervolume, f.expected_utility);
    o << "| " << f.task << " | " << f.perturbation << " |" << buf << "\n";
  }
  if (!steps.empty()) {
    o << "\n### Steps between neighbouring preferences, paired on seeds (mean over tasks ± one standard error)\n\n"
      << "| perturbation | ρ | from → to | pairs | ΔR_eff | ΔR_safe |\n|---|---|---|---|---|---|\n";
    for (const auto& s : steps) {  // the labels apart: a user's may be long
      o << "| " << s.perturbation << " | ";
      std::snprintf(buf, sizeof buf, "%.2f | ", s.keep_ratio);
      o << buf << s.from << " → " << s.to << " |";
      std::snprintf(buf, sizeof buf, " %d | %+.2f ± %.2f | %+.2f ± %.2f |\n", s.pairs, s.mean[0], s.se[0], s.mean[1], s.se[1]);
      o << buf;
    }
  }
  return o.str();
}

long report_successes(const nlohmann::json& report) {
  long n = 0;
  for (const auto& c : report.at("cells")) n += c.at("successes").get<long>();
  return n;
}

long report_successes(const std::string& path) {
  try {
    return report_successes(nlohmann::json::parse(read_file(path)));
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read the evaluation report '" + path + "': " + e.what());
  }
}

}  // namespace sieve::eval
