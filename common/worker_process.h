// Starting a worker process that is a fresh exec of this binary (/proc/self/exe), joined to
// the parent by a socket pair: the render workers (sim/render_process.h) and the pools'
// workers (common/worker_pool.h). The child recognises its role by an environment variable:
// a render worker before main() runs, a pool worker at the top of main().
#pragma once
#include <sys/types.h>

#include <string>
#include <vector>

namespace sieve {

struct WorkerProcess {
  pid_t pid = -1;
  int fd = -1;  // the parent's end of the socket pair (close-on-exec)
};

// Starts this binary as `argv0` with the socket's other end as file descriptor `child_fd`,
// no signal blocked, and this process's environment less the variables whose names start
// with `drop_prefix`, plus `set` ("NAME=value" each). Throws std::runtime_error if the
// socket pair or the process cannot be made.
WorkerProcess spawn_self(const char* argv0, int child_fd, const std::string& drop_prefix,
                         const std::vector<std::string>& set);

}  // namespace sieve
