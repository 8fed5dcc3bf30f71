// A pool job kind (worker_pool.h) whose request and reply are checksummed containers
// (binio.h), both sides written once: a kind names its containers' magics and version and
// says what a worker does with a request's fields; it gets the jobs it sends made, and in the
// worker the request opened, the reply closed and a request or reply with bytes left over
// refused. Every kind of Sieve's pools (evaluation episodes, expert episodes, GRPO rollouts,
// stage-II collection) is one of these.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "common/binio.h"
#include "common/worker_pool.h"

namespace sieve {

class PoolJobKind {
 public:
  // In a worker, on its only thread: reads the request's fields and writes the reply's. A
  // throw becomes the job's error in the parent.
  using Serve = std::function<void(BinaryReader& request, BinaryWriter& reply)>;

  // Registers the kind `name`: one static object in the file that sends its jobs. Requests
  // are containers of request_magic, replies of reply_magic, both of `version`; the magics
  // must outlive the object (string literals or constants).
  PoolJobKind(const char* name, const char* request_magic, const char* reply_magic, uint32_t version, Serve serve);

  // A job of this kind whose request's fields put writes; `name` is the job in words, for
  // messages.
  PoolJob job(const std::function<void(BinaryWriter&)>& put, std::string name) const;

  // Runs jobs made by job() on pool (see WorkerPool::run): read(i, reply) reads job i's reply
  // on the calling thread, once per job, in the order jobs finish.
  void run(WorkerPool& pool, const std::vector<PoolJob>& jobs, const std::function<void(size_t, BinaryReader&)>& read,
           const std::function<bool()>& should_stop = {}) const;

 private:
  std::string name_;
  const char* request_magic_;
  const char* reply_magic_;
  uint32_t version_;
  WorkerKind kind_;
};

}  // namespace sieve
