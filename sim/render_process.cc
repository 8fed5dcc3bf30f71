// Rendering in a worker process: the protocol over a socket pair, both sides. See render_process.h.
#include "sim/render_process.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <map>
#include <stdexcept>
#include <string>

#include "common/worker_process.h"
#include "sim/render.h"


namespace sieve::sim {

namespace {

constexpr const char* kWorkerEnv = "SIEVE_RENDER_WORKER_FD";
constexpr int kWorkerFd = 197;  // the socket's number in the child

enum Op : uint32_t { kLoad = 1, kRender = 2, kFree = 3 };

struct Header {
  uint32_t op;
  uint32_t id;
  uint64_t len;
};

// The model's and the data's plain fields come before their `buffer` pointer; everything
// after it points into the buffer.
constexpr size_t kModelHead = offsetof(mjModel, buffer);
constexpr size_t kDataHead = offsetof(mjData, buffer);

bool read_all(int fd, void* p, size_t n) {
  auto* c = static_cast<char*>(p);
  while (n > 0) {
    ssize_t r = ::read(fd, c, n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    c += r;
    n -= static_cast<size_t>(r);
  }
  return true;
}

// Sends every byte of iov (modified as it goes); false when the peer is gone. MSG_NOSIGNAL:
// a dead peer is an error, not a SIGPIPE.
bool send_all(int fd, std::vector<iovec> iov) {
  size_t i = 0;
  while (i < iov.size()) {
    msghdr msg{};
    msg.msg_iov = iov.data() + i;
    msg.msg_iovlen = iov.size() - i;
    ssize_t w = ::sendmsg(fd, &msg, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    size_t left = static_cast<size_t>(w);
    while (i < iov.size() && left >= iov[i].iov_len) left -= iov[i++].iov_len;
    if (i < iov.size()) {
      iov[i].iov_base = static_cast<char*>(iov[i].iov_base) + left;
      iov[i].iov_len -= left;
    }
  }
  return true;
}

iovec io(const void* p, size_t n) { return iovec{const_cast<void*>(p), n}; }

// ---- the worker process ----------------------------------------------------------------

struct WorkerScene {
  mjModel* m = nullptr;
  mjData* d = nullptr;
  std::unique_ptr<Renderer> r;
  ~WorkerScene() {
    r.reset();
    if (d) mj_deleteData(d);
    if (m) mj_deleteModel(m);
  }
};

mjModel* load_model_bytes(const char* data, size_t n) {
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  if (mj_makeEmptyFileVFS(vfs.get(), "scene.mjb", static_cast<int>(n)) != 0)
    throw std::runtime_error("cannot make the model file in the VFS");
  int i = mj_findFileVFS(vfs.get(), "scene.mjb");
  std::memcpy(vfs->filedata[i], data, n);
  mjModel* m = mj_loadModel("scene.mjb", vfs.get());
  mj_deleteVFS(vfs.get());
  if (!m) throw std::runtime_error("the worker could not load the model");
  return m;
}

void reply(int fd, int32_t status, const void* body, size_t n) {
  uint64_t len = n;
  send_all(fd, {io(&status, sizeof status), io(&len, sizeof len), io(body, n)});
}

void reply_error(int fd, const std::string& msg) { reply(fd, 1, msg.data(), msg.size()); }

void serve_render(int fd, WorkerScene& s, const std::vector<char>& p) {
  int32_t size = 0, n = 0;
  if (p.size() < 8) throw std::runtime_error("short render request");
  std::memcpy(&size, p.data(), 4);
  std::memcpy(&n, p.data() + 4, 4);
  if (n < 1 || n > 16) throw std::runtime_error("bad camera count");
  size_t off = 8 + 4 * static_cast<size_t>(n);
  size_t want = off + kModelHead + static_cast<size_t>(s.m->nbuffer) + kDataHead + static_cast<size_t>(s.d->nbuffer);
  if (p.size() != want) throw std::runtime_error("render request of the wrong size for this model");
  std::vector<int> cams(static_cast<size_t>(n));
  std::memcpy(cams.data(), p.data() + 8, 4 * static_cast<size_t>(n));
  // The pointer fields and the buffers' sizes are the worker's own; the values are the
  // parent's, byte for byte.
  std::memcpy(static_cast<void*>(s.m), p.data() + off, kModelHead);
  off += kModelHead;
  std::memcpy(s.m->buffer, p.data() + off, static_cast<size_t>(s.m->nbuffer));
  off += static_cast<size_t>(s.m->nbuffer);
  std::memcpy(static_cast<void*>(s.d), p.data() + off, kDataHead);
  off += kDataHead;
  std::memcpy(s.d->buffer, p.data() + off, static_cast<size_t>(s.d->nbuffer));
  const size_t frame = static_cast<size_t>(size) * size * 3;
  std::vector<uint8_t> px(frame * static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) s.r->render(s.m, s.d, cams[static_cast<size_t>(i)], size, px.data() + frame * i);
  reply(fd, 0, px.data(), px.size());
}

[[noreturn]] void worker_main(int fd) {
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  std::map<uint32_t, std::unique_ptr<WorkerScene>> scenes;
  for (;;) {
    Header h{};
    if (!read_all(fd, &h, sizeof h)) _exit(0);
    std::vector<char> p(h.len);
    if (h.len && !read_all(fd, p.data(), h.len)) _exit(0);
    try {
      if (h.op == kLoad) {
        auto s = std::make_unique<WorkerScene>();
        s->m = load_model_bytes(p.data(), p.size());
        s->d = mj_makeData(s->m);
        s->r = std::make_unique<Renderer>(s->m);
        int32_t max_size = s->r->max_size();
        scenes[h.id] = std::move(s);
        reply(fd, 0, &max_size, sizeof max_size);
      } else if (h.op == kRender) {
        auto it = scenes.find(h.id);
        if (it == scenes.end()) throw std::runtime_error("unknown scene");
        serve_render(fd, *it->second, p);
      } else if (h.op == kFree) {
        scenes.erase(h.id);
      } else {
        throw std::runtime_error("unknown request");
      }
    } catch (const std::exception& e) {
      if (h.op != kFree) reply_error(fd, e.what());
    }
  }
}

// A process started with SIEVE_RENDER_WORKER_FD set is a render worker: it serves the socket
// and exits before main() runs. This lives beside RemoteScene, so every binary that can start
// a worker is one.
struct WorkerEntry {
  WorkerEntry() {
    const char* v = std::getenv(kWorkerEnv);
    if (!v) return;
    int fd = std::atoi(v);
    // The parent ends the worker (it closes the socket, or dies); a Ctrl-C or SIGTERM sent to
    // the whole group must not look like a crash in the middle of a frame.
    signal(SIGINT, SIG_IGN);
    signal(SIGTERM, SIG_IGN);
    close_range(3, static_cast<unsigned>(fd) - 1, 0);  // nothing else of the parent's
    close_range(static_cast<unsigned>(fd) + 1, ~0U, 0);
    worker_main(fd);
  }
} worker_entry;

// ---- the parent's side -----------------------------------------------------------------

thread_local bool tl_remote = false;

// This thread's worker process.
class WorkerClient {
 public:
  ~WorkerClient() {
    if (fd_ >= 0) ::close(fd_);
    if (pid_ > 0) waitpid(pid_, nullptr, 0);
  }
  uint32_t next_id() { return ++last_id_; }
  int pid() const { return fd_ >= 0 ? static_cast<int>(pid_) : -1; }

  // Sends a request and reads the reply body; throws with the worker's message on error.
  std::vector<char> call(uint32_t op, uint32_t id, std::vector<iovec> body) {
    start();
    Header h{op, id, 0};
    for (const auto& v : body) h.len += v.iov_len;
    body.insert(body.begin(), io(&h, sizeof h));
    if (!send_all(fd_, std::move(body))) fail("the render worker process exited");
    if (op == kFree) return {};
    int32_t status = 0;
    uint64_t len = 0;
    if (!read_all(fd_, &status, sizeof status) || !read_all(fd_, &len, sizeof len))
      fail("the render worker process exited");
    std::vector<char> out(len);
    if (len && !read_all(fd_, out.data(), len)) fail("the render worker process exited");
    if (status != 0) throw std::runtime_error("render worker: " + std::string(out.begin(), out.end()));
    return out;
  }

 private:
  [[noreturn]] void fail(const std::string& msg) {
    ::close(fd_);
    fd_ = -1;
    if (pid_ > 0) waitpid(pid_, nullptr, 0);
    pid_ = -1;
    throw std::runtime_error(msg);
  }

  void start() {
    if (fd_ >= 0) return;
    WorkerProcess w = spawn_self("sieve-render-worker", kWorkerFd, kWorkerEnv,
                                 {std::string(kWorkerEnv) + "=" + std::to_string(kWorkerFd)});
    fd_ = w.fd;
    pid_ = w.pid;
  }

  int fd_ = -1;
  pid_t pid_ = -1;
  uint32_t last_id_ = 0;
};

WorkerClient& client() {
  thread_local WorkerClient c;
  return c;
}

bool processes_allowed() {
  static const bool allowed = [] {
    const char* v = std::getenv("SIEVE_RENDER_PROCESSES");
    return !(v && std::strcmp(v, "0") == 0);
  }();
  return allowed;
}

}  // namespace

RenderInWorkerProcess::RenderInWorkerProcess(bool on) : prev_(tl_remote) { tl_remote = on && processes_allowed(); }
RenderInWorkerProcess::~RenderInWorkerProcess() { tl_remote = prev_; }
bool render_in_worker_process() { return tl_remote; }
int render_worker_pid() { return client().pid(); }

RemoteScene::RemoteScene(const mjModel* m) {
  int n = mj_sizeModel(m);
  std::vector<char> mjb(static_cast<size_t>(n));
  mj_saveModel(m, nullptr, mjb.data(), n);
  id_ = client().next_id();
  auto r = client().call(kLoad, id_, {io(mjb.data(), mjb.size())});
  if (r.size() != sizeof(int32_t)) throw std::runtime_error("render worker: bad load reply");
  int32_t s = 0;
  std::memcpy(&s, r.data(), sizeof s);
  max_size_ = s;
}

RemoteScene::~RemoteScene() {
  try {
    client().call(kFree, id_, {});
  } catch (const std::exception&) {
    // the worker is gone; nothing to free
  }
}

void RemoteScene::render(const mjModel* m, const mjData* d, const int* cams, uint8_t* const* rgb, int n, int size) {
  if (size <= 0 || size > max_size_)
    throw std::invalid_argument("render size " + std::to_string(size) + " outside 1.." + std::to_string(max_size_));
  static_assert(sizeof(int) == sizeof(int32_t), "camera ids go over the wire as int32");
  int32_t head[2] = {size, n};
  const size_t frame = static_cast<size_t>(size) * size * 3;
  auto px = client().call(kRender, id_,
                          {io(head, sizeof head), io(cams, 4 * static_cast<size_t>(n)), io(m, kModelHead),
                           io(m->buffer, static_cast<size_t>(m->nbuffer)), io(d, kDataHead),
                           io(d->buffer, static_cast<size_t>(d->nbuffer))});
  if (px.size() != frame * static_cast<size_t>(n)) throw std::runtime_error("render worker: bad frame size");
  for (int i = 0; i < n; ++i) std::memcpy(rgb[i], px.data() + frame * i, frame);
}

}  // namespace sieve::sim
