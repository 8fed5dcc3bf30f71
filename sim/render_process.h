// Rendering in a worker process. OSMesa's contexts in one process share one llvmpipe screen,
// and two threads rendering at once crashed inside libOSMesa (see render.cc), so in-process
// rendering is serialised by a lock and episode workers, which spend most of a step rendering,
// ran on about one core however many there were. A thread inside a RenderInWorkerProcess
// scope instead renders through its own child process: a fresh exec of this binary whose GL
// is its own. Each frame sends the model's and the data's state (their scalar headers and
// buffers, a few hundred kB) and gets the pixels back, so lights, materials and cameras edited
// in the model are honoured exactly as in process; the pixels are the same bytes.
//
// The child is started on the thread's first remote Renderer, serves every Renderer of that
// thread, and exits when the thread ends (its socket closes) or the parent dies.
// SIEVE_RENDER_PROCESSES=0 turns worker processes off (every thread renders in process,
// under the lock).
#pragma once
#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <vector>

namespace sieve::sim {

// While alive (and `on`), Renderers created on this thread render in a worker process.
class RenderInWorkerProcess {
 public:
  explicit RenderInWorkerProcess(bool on = true);
  ~RenderInWorkerProcess();
  RenderInWorkerProcess(const RenderInWorkerProcess&) = delete;
  RenderInWorkerProcess& operator=(const RenderInWorkerProcess&) = delete;

 private:
  bool prev_;
};

// True when a Renderer created now on this thread should render in a worker process.
bool render_in_worker_process();

// The process id of this thread's worker, or -1 when it has none (diagnostics, tests).
int render_worker_pid();

// One model's handle in this thread's worker process.
class RemoteScene {
 public:
  // Sends the model (mj_saveModel) to the thread's worker, starting it if needed.
  explicit RemoteScene(const mjModel* m);
  ~RemoteScene();
  RemoteScene(const RemoteScene&) = delete;
  RemoteScene& operator=(const RemoteScene&) = delete;

  int max_size() const { return max_size_; }
  // Renders n fixed cameras at size x size into rgb[i] (size*size*3 bytes each, top row
  // first) from the current state of m and d (m must be the model this scene was made from).
  void render(const mjModel* m, const mjData* d, const int* cams, uint8_t* const* rgb, int n, int size);

 private:
  uint32_t id_ = 0;
  int max_size_ = 0;
};

}  // namespace sieve::sim
