// Starting this binary again as a worker process on a socket pair. See worker_process.h.
#include "common/worker_process.h"

#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

extern char** environ;

namespace sieve {

WorkerProcess spawn_self(const char* argv0, int child_fd, const std::string& drop_prefix,
                         const std::vector<std::string>& set) {
  int sv[2];
  if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    throw std::runtime_error(std::string("socketpair: ") + std::strerror(errno));
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, sv[1], child_fd);  // dup2 clears CLOEXEC
  std::vector<std::string> env_s;
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, drop_prefix.c_str(), drop_prefix.size()) != 0) env_s.emplace_back(*e);
  env_s.insert(env_s.end(), set.begin(), set.end());
  std::vector<char*> envp;
  for (auto& s : env_s) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::string arg0 = argv0;
  char* argv[] = {arg0.data(), nullptr};
  // The worker starts with no signal blocked, whatever the calling thread blocks.
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t none;
  sigemptyset(&none);
  posix_spawnattr_setsigmask(&attr, &none);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK);
  pid_t pid = 0;
  int rc = posix_spawn(&pid, "/proc/self/exe", &fa, &attr, argv, envp.data());
  posix_spawnattr_destroy(&attr);
  posix_spawn_file_actions_destroy(&fa);
  ::close(sv[1]);
  if (rc != 0) {
    ::close(sv[0]);
    throw std::runtime_error(std::string("cannot start a worker process: ") + std::strerror(rc));
  }
  return {pid, sv[0]};
}

}  // namespace sieve
