// A pool of worker processes, each a fresh exec of this binary, that serves typed jobs: the
// way Sieve's episode loops (evaluation, demonstrations, GRPO rollouts, stage-II collection)
// use several cores. A worker owns whatever a job kind keeps between jobs (a loaded policy, its
// MuJoCo data and OSMesa context) and runs one job at a time on its only thread, so it renders
// in process with no lock; only requests go in and replies come out, as length-prefixed frames
// over a socket pair. A worker that dies is reported with the job it was running and
// restarted; the job runs again, so none is lost or counted twice. A job kind's reply must
// depend on its request alone, which makes results independent of the worker count.
//
// A program whose workers serve jobs calls serve_if_pool_worker() first thing in main(), after
// every static initialiser has run (so every kind is registered and every table built).
// SIEVE_EPISODE_PROCESSES=0 turns the pools off: callers then run their jobs on threads.
#pragma once
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace sieve {

// A job kind's code in the worker: the request's bytes in, the reply's bytes out. It runs on
// the worker's only thread; a throw becomes the job's error in the parent.
using WorkerHandler = std::function<std::string(const std::string& request)>;

// Registers a job kind; one static object in the file that sends jobs of that kind. (Kinds
// whose requests and replies are binio containers register through PoolJobKind, pool_kind.h.)
struct WorkerKind {
  WorkerKind(const char* name, WorkerHandler handler);
};

// When this process was started as a pool worker: serves jobs until the parent closes the
// socket, then exits. Otherwise returns at once, and from then on this program may start pools.
void serve_if_pool_worker();

// Whether jobs may go to worker processes: this program's main() serves pool workers and
// SIEVE_EPISODE_PROCESSES is unset or not "0".
bool worker_processes_enabled();
// Overrides SIEVE_EPISODE_PROCESSES for this process (benchmarks compare the two).
void set_worker_processes(bool on);

struct PoolJob {
  std::string kind;     // a registered WorkerKind
  std::string request;  // the handler's input
  std::string name;     // the job in words, for messages ("drawer-open seed 5 ...")
};

// Worker processes, started when first needed and kept between run() calls (a trainer keeps
// one pool for all its iterations); the destructor ends them. Not thread-safe.
class WorkerPool {
 public:
  explicit WorkerPool(int workers);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Runs every job; on_done(i, reply) runs on the calling thread once per job i, in the order
  // jobs finish (it may move the reply out). should_stop (optional) is asked before each job
  // is handed out: once it says true no new job starts and the running ones finish. A job
  // whose worker dies 3 times, an error thrown by a handler, or an exception from on_done
  // ends the run with std::runtime_error naming the job (the workers are then ended too).
  void run(const std::vector<PoolJob>& jobs, const std::function<void(size_t, std::string&)>& on_done,
           const std::function<bool()>& should_stop = {});
  int size() const { return static_cast<int>(workers_.size()); }

 private:
  struct Worker {
    int pid = -1, fd = -1;
    long job = -1;    // the job it runs, -1 when idle
    std::string buf;  // bytes read and not yet taken
  };
  void end_all();
  std::vector<Worker> workers_;
};

// The process ids of every pool worker now running (tests kill one to check recovery).
std::vector<int> pool_worker_pids();

}  // namespace sieve
