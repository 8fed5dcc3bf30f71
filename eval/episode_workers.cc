// Evaluation episodes on the calling thread and on episode worker processes (both sides of
// the socket). See episode_workers.h.
#include "eval/episode_workers.h"

#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "common/worker_process.h"
#include "eval/eval.h"
#include "eval/threads.h"
#include "policy/checkpoint.h"

namespace sieve::eval {

namespace {

using nlohmann::json;

constexpr const char* kFdEnv = "SIEVE_EPISODE_WORKER_FD";
constexpr const char* kPolicyEnv = "SIEVE_EPISODE_WORKER_POLICY";
constexpr int kWorkerFd = 198;     // the socket's number in the child
constexpr int kMaxTriesPerJob = 3;  // a job whose worker dies this often ends the run

// Passes a recorder every step the policy takes.
class RecordingController : public sim::Controller {
 public:
  RecordingController(PolicyController& inner, EpisodeRecorder& rec) : inner_(inner), rec_(rec) {}
  void begin(sim::Env& env, const sim::EpisodeSpec& spec) override { inner_.begin(env, spec); }
  sim::Action act(sim::Env& env, const sim::Observation& obs) override {
    sim::Action a = inner_.act(env, obs);
    rec_.step(env, inner_.last_kept());
    return a;
  }

 private:
  PolicyController& inner_;
  EpisodeRecorder& rec_;
};

// A worker has one job at a time, so neither line names the job.
json job_json(const EpisodeJob& j) {
  return {{"task", j.task},
          {"perturbation", j.perturbation},
          {"keep", j.keep_ratio},
          {"w", {j.preference[0], j.preference[1]}},
          {"exec", j.exec_steps},
          {"ranking", static_cast<int>(j.ranking)},
          {"seed", j.seed}};
}

EpisodeJob job_of(const json& m) {
  EpisodeJob j;
  j.task = m.at("task").get<std::string>();
  j.perturbation = m.at("perturbation").get<std::string>();
  j.keep_ratio = m.at("keep").get<double>();
  j.preference = {m.at("w").at(0).get<float>(), m.at("w").at(1).get<float>()};
  j.exec_steps = m.at("exec").get<int>();
  j.ranking = static_cast<policy::Ranking>(m.at("ranking").get<int>());
  j.seed = m.at("seed").get<uint64_t>();
  return j;
}

// Writes all of s; false when the peer is gone (MSG_NOSIGNAL: no SIGPIPE).
bool send_line(int fd, std::string s) {
  s += '\n';
  size_t off = 0;
  while (off < s.size()) {
    ssize_t w = ::send(fd, s.data() + off, s.size() - off, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    off += static_cast<size_t>(w);
  }
  return true;
}

// Reads what is available into buf; false on end of file or error.
bool read_some(int fd, std::string& buf) {
  char tmp[4096];
  ssize_t r;
  do r = ::read(fd, tmp, sizeof tmp);
  while (r < 0 && errno == EINTR);
  if (r <= 0) return false;
  buf.append(tmp, static_cast<size_t>(r));
  return true;
}

// Takes one complete line out of buf, if there is one.
bool take_line(std::string& buf, std::string& line) {
  size_t nl = buf.find('\n');
  if (nl == std::string::npos) return false;
  line = buf.substr(0, nl);
  buf.erase(0, nl + 1);
  return true;
}

// ---- the child's side ------------------------------------------------------------------

// Serves jobs on fd until the parent closes it: one JSON line in, one JSON line out.
int worker_main(int fd, const std::string& ckpt_path) {
  SingleThreadOmp one_thread;
  std::unique_ptr<policy::Checkpoint> ck;
  std::unique_ptr<policy::Policy> pol;
  std::unique_ptr<EpisodeRunner> runner;
  std::string load_error;
  try {
    ck = std::make_unique<policy::Checkpoint>(policy::load_checkpoint(ckpt_path));
    pol = std::make_unique<policy::Policy>(ck->make_policy());
    runner = std::make_unique<EpisodeRunner>(*pol, ck->tokenizer);
  } catch (const std::exception& e) {
    load_error = std::string("cannot load the policy: ") + e.what();
  }
  std::string buf, line;
  while (true) {
    while (!take_line(buf, line))
      if (!read_some(fd, buf)) return 0;  // the parent is done with us
    json reply;
    try {
      if (!runner) throw std::runtime_error(load_error);
      EpisodeOutcome o = runner->run(job_of(json::parse(line)));
      reply = {{"success", o.success}, {"length", o.length},
               {"returns", {o.returns[0], o.returns[1]}}, {"mean_kept", o.mean_kept}};
    } catch (const std::exception& e) {
      reply = {{"error", e.what()}};
    } catch (...) {
      reply = {{"error", "an exception of unknown type"}};
    }
    if (!send_line(fd, reply.dump(-1, ' ', false, json::error_handler_t::replace))) return 0;
  }
}

// A process started with SIEVE_EPISODE_WORKER_FD set is an episode worker: it serves the
// socket and exits before main() runs (the render workers' pattern, sim/render_process.cc).
struct WorkerEntry {
  WorkerEntry() {
    const char* v = std::getenv(kFdEnv);
    if (!v) return;
    const int fd = std::atoi(v);
    prctl(PR_SET_PDEATHSIG, SIGKILL);  // never outlive the parent
    // A Ctrl-C or a service manager's SIGTERM reaches the whole group; the parent decides when
    // workers end (it closes their socket), so a stop is never mistaken for a crash.
    signal(SIGINT, SIG_IGN);
    signal(SIGTERM, SIG_IGN);
    close_range(3, static_cast<unsigned>(fd) - 1, 0);
    close_range(static_cast<unsigned>(fd) + 1, ~0U, 0);
    const char* path = std::getenv(kPolicyEnv);
    const std::string ckpt = path ? path : "";
    unsetenv(kFdEnv);
    unsetenv(kPolicyEnv);
    std::_Exit(worker_main(fd, ckpt));
  }
} worker_entry;

// ---- the parent's side -----------------------------------------------------------------

std::mutex g_pids_mu;
std::vector<int> g_pids;

void note_pid(int pid, bool alive) {
  std::lock_guard<std::mutex> lk(g_pids_mu);
  if (alive) g_pids.push_back(pid);
  else g_pids.erase(std::remove(g_pids.begin(), g_pids.end(), pid), g_pids.end());
}

struct Worker {
  pid_t pid = -1;
  int fd = -1;
  long job = -1;  // the job it runs, -1 when idle
  std::string buf;
};

void spawn(Worker& w, const std::string& ckpt_path) {
  WorkerProcess p = spawn_self("sieve-episode-worker", kWorkerFd, "SIEVE_EPISODE_WORKER_",
                               {std::string(kFdEnv) + "=" + std::to_string(kWorkerFd),
                                std::string(kPolicyEnv) + "=" + ckpt_path});
  w = Worker{};
  w.pid = p.pid;
  w.fd = p.fd;
  note_pid(p.pid, true);
}

// How a child ended, in words.
std::string reap(Worker& w) {
  if (w.fd >= 0) ::close(w.fd);
  w.fd = -1;
  int status = 0;
  std::string how = "ended";
  pid_t r = -1;
  if (w.pid > 0)
    do r = waitpid(w.pid, &status, 0);
    while (r < 0 && errno == EINTR);
  if (w.pid > 0 && r == w.pid) {
    if (WIFSIGNALED(status)) how = std::string("was killed by signal ") + std::to_string(WTERMSIG(status));
    else if (WIFEXITED(status)) how = "exited with status " + std::to_string(WEXITSTATUS(status));
  }
  note_pid(w.pid, false);
  w.pid = -1;
  return how;
}

// Owns the children: on any exit from the run, closes their sockets (they exit on EOF),
// kills those still running and waits for all.
struct Pool {
  std::vector<Worker> workers;
  ~Pool() {
    for (auto& w : workers)
      if (w.pid > 0) {
        ::kill(w.pid, SIGKILL);  // idle ones would exit on EOF, but one stuck starting up would not
        reap(w);
      }
  }
};

std::string describe(const EpisodeJob& j) {
  return j.task + " seed " + std::to_string(j.seed) + " (" + j.perturbation + ", keep " +
         std::to_string(j.keep_ratio).substr(0, 4) + ")";
}

}  // namespace

EpisodeRunner::EpisodeRunner(const policy::Policy& policy, const policy::Tokenizer& tok)
    : policy_(policy), ctl_(policy, tok, PolicyRunConfig{}) {}

EpisodeOutcome EpisodeRunner::run(const EpisodeJob& job, EpisodeRecorder* rec) {
  const sim::Perturbation perturb = sim::Perturbation::parse(job.perturbation);
  auto& env = envs_[job.task + "|" + job.perturbation];
  if (!env) {
    sim::EnvConfig ec;
    ec.image_size = policy_.config().image_size;
    ec.lazy_images = true;
    ec.perturb = perturb;
    env = std::make_unique<sim::Env>(job.task, ec);
  }
  PolicyRunConfig rc;
  rc.keep_ratio = job.keep_ratio;
  rc.preference = job.preference;
  rc.exec_steps = job.exec_steps;
  rc.ranking = job.ranking;
  ctl_.set_config(rc);
  sim::EpisodeSpec spec;
  spec.task = job.task;
  spec.seed = job.seed;
  spec.perturb = perturb;
  sim::EpisodeResult res;
  if (rec) {
    RecordingController rc_ctl(ctl_, *rec);
    res = sim::run_episode(*env, rc_ctl, spec, false);
  } else {
    res = sim::run_episode(*env, ctl_, spec, false);
  }
  return {res.success, res.length, res.returns, ctl_.mean_kept()};
}

namespace {
std::atomic<int> g_processes{-1};  // -1: not yet read from SIEVE_EPISODE_PROCESSES
}  // namespace

bool episode_processes_enabled() {
  if (g_processes.load() < 0) {
    const char* v = std::getenv("SIEVE_EPISODE_PROCESSES");
    g_processes = (v && std::strcmp(v, "0") == 0) ? 0 : 1;
  }
  return g_processes.load() == 1;
}

void set_episode_processes(bool on) { g_processes = on ? 1 : 0; }

std::vector<int> episode_worker_pids() {
  std::lock_guard<std::mutex> lk(g_pids_mu);
  return g_pids;
}

void run_in_worker_processes(const std::string& ckpt_path, const std::vector<EpisodeJob>& jobs, int workers,
                             const std::function<void(size_t, const EpisodeOutcome&)>& on_done,
                             const std::function<bool()>& should_stop) {
  if (jobs.empty()) return;
  std::deque<size_t> pending;
  for (size_t i = 0; i < jobs.size(); ++i) pending.push_back(i);
  std::vector<int> tries(jobs.size(), 0);
  int refused = 0;  // jobs in a row that a fresh worker could not even be sent
  Pool pool;
  pool.workers.resize(static_cast<size_t>(std::max(1, std::min<int>(workers, static_cast<int>(jobs.size())))));
  for (auto& w : pool.workers) spawn(w, ckpt_path);
  bool stopping = false;
  // A worker died while running its job: say so and put the job back at the front. The
  // worker is started again when there is work for it.
  auto lost = [&](Worker& w) {
    const size_t j = static_cast<size_t>(w.job);
    const std::string how = reap(w);
    w.job = -1;
    if (++tries[j] >= kMaxTriesPerJob)
      throw std::runtime_error("episode " + describe(jobs[j]) + ": its worker process " + how + " " +
                               std::to_string(kMaxTriesPerJob) + " times");
    spdlog::warn("episode worker process {} while running {}; restarting it, the episode runs again", how,
                 describe(jobs[j]));
    pending.push_front(j);
  };
  while (true) {
    for (auto& w : pool.workers) {
      if (w.job >= 0) continue;
      if (!stopping && should_stop && should_stop()) stopping = true;
      if (stopping || pending.empty()) continue;
      if (w.pid < 0) spawn(w, ckpt_path);
      const size_t j = pending.front();
      pending.pop_front();
      if (send_line(w.fd, job_json(jobs[j]).dump())) {
        w.job = static_cast<long>(j);
        refused = 0;
        continue;
      }
      // The worker died before it got the job (idle, or starting): the job never ran.
      reap(w);
      pending.push_front(j);
      if (++refused > 2 * static_cast<int>(pool.workers.size()) + kMaxTriesPerJob)
        throw std::runtime_error("episode worker processes die before they take a job");
    }
    std::vector<pollfd> fds;
    std::vector<Worker*> busy;
    for (auto& w : pool.workers)
      if (w.job >= 0) {
        fds.push_back({w.fd, POLLIN, 0});
        busy.push_back(&w);
      }
    if (busy.empty()) {
      if (stopping || pending.empty()) break;  // every job done, or stopping with none running
      continue;                                // a job went back to pending: hand it out again
    }
    if (::poll(fds.data(), fds.size(), -1) < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
    }
    for (size_t k = 0; k < busy.size(); ++k) {
      if (!(fds[k].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      Worker& w = *busy[k];
      if (!read_some(w.fd, w.buf)) {
        lost(w);
        continue;
      }
      std::string line;
      while (w.job >= 0 && take_line(w.buf, line)) {
        const size_t j = static_cast<size_t>(w.job);
        EpisodeOutcome o;
        try {
          json m = json::parse(line);
          if (m.contains("error")) throw std::runtime_error(m["error"].get<std::string>());
          o = {m.at("success").get<bool>(), m.at("length").get<int>(),
               {m.at("returns").at(0).get<double>(), m.at("returns").at(1).get<double>()},
               m.at("mean_kept").get<double>()};
        } catch (const std::exception& e) {
          throw std::runtime_error("episode " + describe(jobs[j]) + ": " + e.what());
        }
        w.job = -1;
        on_done(j, o);
      }
    }
  }
}

}  // namespace sieve::eval
