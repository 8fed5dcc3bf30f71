// Worker processes serving typed jobs, both sides of the socket. See worker_pool.h.
// Frames: u64 length, then that many bytes. A request's bytes are u32 kind length, the kind,
// then the handler's input; a reply's are one status byte (0 ok, 1 error) and the handler's
// output or the error's message.
#include "common/worker_pool.h"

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
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <map>
#include <mutex>
#include <stdexcept>

#include "common/worker_process.h"

namespace sieve {

namespace {

constexpr const char* kFdEnv = "SIEVE_POOL_WORKER_FD";
constexpr int kWorkerFd = 198;      // the socket's number in the child
constexpr int kMaxTriesPerJob = 3;  // a job whose worker dies this often ends the run
constexpr uint64_t kMaxFrame = uint64_t{1} << 34;

std::map<std::string, WorkerHandler>& kinds() {
  static std::map<std::string, WorkerHandler> k;
  return k;
}

std::atomic<bool> g_served{false};  // serve_if_pool_worker() ran in this process
std::atomic<int> g_enabled{-1};     // -1: not yet read from SIEVE_EPISODE_PROCESSES

std::mutex g_pids_mu;
std::vector<int> g_pids;

void note_pid(int pid, bool alive) {
  std::lock_guard<std::mutex> lk(g_pids_mu);
  if (alive) g_pids.push_back(pid);
  else g_pids.erase(std::remove(g_pids.begin(), g_pids.end(), pid), g_pids.end());
}

// Writes all of a frame; false when the peer is gone (MSG_NOSIGNAL: no SIGPIPE).
bool send_frame(int fd, const std::string& head, const std::string& body) {
  const uint64_t n = head.size() + body.size();
  const std::string len(reinterpret_cast<const char*>(&n), sizeof n);
  for (const std::string* part : {&len, &head, &body}) {
    size_t off = 0;
    while (off < part->size()) {
      ssize_t w = ::send(fd, part->data() + off, part->size() - off, MSG_NOSIGNAL);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      off += static_cast<size_t>(w);
    }
  }
  return true;
}

// Reads what is available into buf; false on end of file or error.
bool read_some(int fd, std::string& buf) {
  char tmp[1 << 16];
  ssize_t r;
  do r = ::read(fd, tmp, sizeof tmp);
  while (r < 0 && errno == EINTR);
  if (r <= 0) return false;
  buf.append(tmp, static_cast<size_t>(r));
  return true;
}

// Takes one complete frame out of buf, if there is one; throws on a length no peer sends.
bool take_frame(std::string& buf, std::string& frame) {
  if (buf.size() < sizeof(uint64_t)) return false;
  uint64_t n;
  std::memcpy(&n, buf.data(), sizeof n);
  if (n > kMaxFrame) throw std::runtime_error("a frame of " + std::to_string(n) + " bytes");
  if (buf.size() < sizeof n + n) {
    buf.reserve(sizeof n + n);
    return false;
  }
  frame.assign(buf, sizeof n, n);
  buf.erase(0, sizeof n + n);
  return true;
}

// ---- the child's side ------------------------------------------------------------------

std::string run_job(const std::string& frame) {
  uint32_t klen;
  if (frame.size() < sizeof klen) throw std::runtime_error("a request too short to name its kind");
  std::memcpy(&klen, frame.data(), sizeof klen);
  if (frame.size() < sizeof klen + klen) throw std::runtime_error("a request too short to name its kind");
  const std::string kind = frame.substr(sizeof klen, klen);
  auto it = kinds().find(kind);
  if (it == kinds().end()) throw std::runtime_error("no job kind '" + kind + "' in this worker");
  return it->second(frame.substr(sizeof klen + klen));
}

// Serves jobs on fd until the parent closes it.
int worker_main(int fd) {
  std::string buf, frame;
  while (true) {
    try {
      while (!take_frame(buf, frame))
        if (!read_some(fd, buf)) return 0;  // the parent is done with us
    } catch (const std::exception&) {
      return 2;  // the parent would never send this: it is not our parent's protocol
    }
    std::string reply;
    char status = 0;
    try {
      reply = run_job(frame);
    } catch (const std::exception& e) {
      status = 1;
      reply = e.what();
    } catch (...) {
      status = 1;
      reply = "an exception of unknown type";
    }
    if (!send_frame(fd, std::string(1, status), reply)) return 0;
  }
}

}  // namespace

WorkerKind::WorkerKind(const char* name, WorkerHandler handler) { kinds()[name] = std::move(handler); }

void serve_if_pool_worker() {
  g_served = true;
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
  unsetenv(kFdEnv);
  std::_Exit(worker_main(fd));
}

bool worker_processes_enabled() {
  if (g_enabled.load() < 0) {
    const char* v = std::getenv("SIEVE_EPISODE_PROCESSES");
    g_enabled = (v && std::strcmp(v, "0") == 0) ? 0 : 1;
  }
  return g_served.load() && g_enabled.load() == 1;
}

void set_worker_processes(bool on) { g_enabled = on ? 1 : 0; }

std::vector<int> pool_worker_pids() {
  std::lock_guard<std::mutex> lk(g_pids_mu);
  return g_pids;
}

// ---- the parent's side -----------------------------------------------------------------

namespace {

// How a child ended, in words; closes its socket and waits for it.
template <typename W>
std::string reap(W& w) {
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
  w.job = -1;
  w.buf.clear();
  return how;
}

template <typename W>
void spawn(W& w) {
  WorkerProcess p = spawn_self("sieve-worker", kWorkerFd, "SIEVE_POOL_WORKER_",
                               {std::string(kFdEnv) + "=" + std::to_string(kWorkerFd), "OMP_NUM_THREADS=1"});
  w = W{};
  w.pid = p.pid;
  w.fd = p.fd;
  note_pid(p.pid, true);
}

}  // namespace

WorkerPool::WorkerPool(int workers) : workers_(static_cast<size_t>(std::max(1, workers))) {}

WorkerPool::~WorkerPool() { end_all(); }

void WorkerPool::end_all() {
  for (auto& w : workers_)
    if (w.pid > 0) {
      ::kill(w.pid, SIGKILL);  // idle ones would exit on EOF, but one stuck starting up would not
      reap(w);
    }
}

void WorkerPool::run(const std::vector<PoolJob>& jobs, const std::function<void(size_t, std::string&)>& on_done,
                     const std::function<bool()>& should_stop) {
  if (jobs.empty()) return;
  std::vector<std::string> frames(jobs.size());
  for (size_t i = 0; i < jobs.size(); ++i) {
    const uint32_t klen = static_cast<uint32_t>(jobs[i].kind.size());
    frames[i].assign(reinterpret_cast<const char*>(&klen), sizeof klen);
    frames[i] += jobs[i].kind;
  }
  std::deque<size_t> pending;
  for (size_t i = 0; i < jobs.size(); ++i) pending.push_back(i);
  std::vector<int> tries(jobs.size(), 0);
  int refused = 0;  // jobs in a row that a fresh worker could not even be sent
  const size_t used = std::min(workers_.size(), jobs.size());
  bool stopping = false;
  // Any way out of the loop but the end of the jobs leaves no worker half-way through a job.
  struct EndOnThrow {
    WorkerPool& p;
    bool armed = true;
    ~EndOnThrow() {
      if (armed) p.end_all();
    }
  } guard{*this};
  // A worker died while running its job: say so and put the job back at the front. The
  // worker is started again when there is work for it.
  auto lost = [&](Worker& w) {
    const size_t j = static_cast<size_t>(w.job);
    const std::string how = reap(w);
    if (++tries[j] >= kMaxTriesPerJob)
      throw std::runtime_error(jobs[j].name + ": its worker process " + how + " " + std::to_string(kMaxTriesPerJob) +
                               " times");
    spdlog::warn("worker process {} while running {}; restarting it, the job runs again", how, jobs[j].name);
    pending.push_front(j);
  };
  while (true) {
    for (size_t k = 0; k < used; ++k) {
      Worker& w = workers_[k];
      if (w.job >= 0) continue;
      if (!stopping && should_stop && should_stop()) stopping = true;
      if (stopping || pending.empty()) continue;
      if (w.pid < 0) spawn(w);
      const size_t j = pending.front();
      pending.pop_front();
      if (send_frame(w.fd, frames[j], jobs[j].request)) {
        w.job = static_cast<long>(j);
        refused = 0;
        continue;
      }
      // The worker died before it got the job (idle, or starting): the job never ran.
      reap(w);
      pending.push_front(j);
      if (++refused > 2 * static_cast<int>(used) + kMaxTriesPerJob)
        throw std::runtime_error("worker processes die before they take a job");
    }
    std::vector<pollfd> fds;
    std::vector<Worker*> busy;
    for (size_t k = 0; k < used; ++k)
      if (workers_[k].job >= 0) {
        fds.push_back({workers_[k].fd, POLLIN, 0});
        busy.push_back(&workers_[k]);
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
      std::string frame;
      bool have = false;
      try {
        have = take_frame(w.buf, frame);
      } catch (const std::exception& e) {
        throw std::runtime_error(jobs[static_cast<size_t>(w.job)].name + ": its worker replied " + e.what());
      }
      if (!have) continue;
      const size_t j = static_cast<size_t>(w.job);
      w.job = -1;
      if (frame.empty()) throw std::runtime_error(jobs[j].name + ": an empty reply");
      if (frame[0] != 0) throw std::runtime_error(jobs[j].name + ": " + frame.substr(1));
      std::string reply = frame.substr(1);
      on_done(j, reply);
    }
  }
  guard.armed = false;
}

}  // namespace sieve
