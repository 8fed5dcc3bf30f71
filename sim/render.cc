// Offscreen RGB rendering of MuJoCo scenes through OSMesa. See render.h.
#include "sim/render.h"

#include <GL/osmesa.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <string>

#include "sim/render_process.h"

namespace sieve::sim {

namespace {
// Every GL call in the process runs under this lock. OSMesa's contexts share one llvmpipe
// screen, and two threads rendering at once crashed inside libOSMesa about once in a few
// thousand episodes (Mesa 22.3, Debian 12, both times in the same function). The lock costs
// speed: a 2-worker evaluation of 32 episodes took 14-16 s with it and 10.4 s without (both
// with LP_NUM_THREADS=0), since physics and the policy still overlap but rendering does not.
// The crash is too rare to show it gone in a test; no crash has been seen with the lock.
// Episode workers other than the first therefore render in worker processes
// (render_process.h), each with a GL of its own, so they no longer wait on this lock.
std::mutex& gl_mutex() {
  static std::mutex mu;
  return mu;
}

// One OSMesa context per thread; the default framebuffer is tiny since MuJoCo renders into
// its own offscreen framebuffer object.
struct ThreadGl {
  OSMesaContext ctx = nullptr;
  std::vector<uint8_t> buffer;
  ThreadGl() {
    std::lock_guard<std::mutex> lock(gl_mutex());
    // llvmpipe rasterises on its own threads (one per core by default); next to our own
    // workers they only contend, and rendering in the calling thread made a 2-worker
    // evaluation 1.7x faster. Read once, when the first context creates the screen; a
    // value the user set is kept.
    setenv("LP_NUM_THREADS", "0", /*overwrite=*/0);
    ctx = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 8, nullptr);
    if (!ctx) throw std::runtime_error("OSMesaCreateContextExt failed");
    buffer.resize(64 * 64 * 4);
  }
  ~ThreadGl() {
    std::lock_guard<std::mutex> lock(gl_mutex());
    if (ctx) OSMesaDestroyContext(ctx);
  }
  void make_current() {
    if (OSMesaGetCurrentContext() == ctx) return;
    if (!OSMesaMakeCurrent(ctx, buffer.data(), GL_UNSIGNED_BYTE, 64, 64))
      throw std::runtime_error("OSMesaMakeCurrent failed");
  }
};

ThreadGl& thread_gl() {
  thread_local ThreadGl gl;
  return gl;
}

// Holds the GL lock with this thread's context current, for one block of GL calls.
class GlScope {
 public:
  GlScope() : gl_(thread_gl()), lock_(gl_mutex()) { gl_.make_current(); }

 private:
  ThreadGl& gl_;  // created (under its own lock) before lock_ is taken
  std::lock_guard<std::mutex> lock_;
};
}  // namespace

Renderer::Renderer(const mjModel* m) {
  if (render_in_worker_process()) {
    remote_ = std::make_unique<RemoteScene>(m);
    max_size_ = remote_->max_size();
    return;
  }
  GlScope gl;
  mjv_defaultScene(&scene_);
  mjv_defaultOption(&opt_);
  mjv_defaultCamera(&cam_);
  mjr_defaultContext(&con_);
  mjv_makeScene(m, &scene_, 1000);
  // Sieve's scenes have no skybox texture in view, no reflective material and no haze, so
  // these passes draw nothing that reaches a pixel (every task under every perturbation kind
  // renders the same bytes with them off) and cost about 5 % of a 64x64 frame.
  scene_.flags[mjRND_HAZE] = 0;
  scene_.flags[mjRND_SKYBOX] = 0;
  scene_.flags[mjRND_REFLECTION] = 0;
  mjr_makeContext(m, &con_, mjFONTSCALE_50);
  mjr_setBuffer(mjFB_OFFSCREEN, &con_);
  if (con_.currentBuffer != mjFB_OFFSCREEN) {
    mjr_freeContext(&con_);
    mjv_freeScene(&scene_);
    throw std::runtime_error("offscreen rendering is not supported by this GL context");
  }
  max_size_ = std::min(con_.offWidth, con_.offHeight);
}

Renderer::~Renderer() {
  if (remote_) return;  // RemoteScene frees the worker's copy
  GlScope gl;
  mjr_freeContext(&con_);
  mjv_freeScene(&scene_);
}

void Renderer::render(const mjModel* m, mjData* d, const int* cam_ids, uint8_t* const* rgb, int n, int size) {
  for (int i = 0; i < n; ++i)
    if (cam_ids[i] < 0 || cam_ids[i] >= m->ncam) throw std::invalid_argument("bad camera id");
  if (remote_) {
    remote_->render(m, d, cam_ids, rgb, n, size);
    return;
  }
  for (int i = 0; i < n; ++i) render(m, d, cam_ids[i], size, rgb[i]);
}

void Renderer::render(const mjModel* m, mjData* d, int cam_id, int size, uint8_t* rgb) {
  if (remote_) {
    render(m, d, &cam_id, &rgb, 1, size);
    return;
  }
  if (size <= 0 || size > max_size_)
    throw std::invalid_argument("render size " + std::to_string(size) + " outside 1.." +
                                std::to_string(max_size_));
  if (cam_id < 0 || cam_id >= m->ncam) throw std::invalid_argument("bad camera id");
  cam_.type = mjCAMERA_FIXED;
  cam_.fixedcamid = cam_id;
  mjrRect viewport = {0, 0, size, size};
  mjv_updateScene(m, d, &opt_, nullptr, &cam_, mjCAT_ALL, &scene_);  // CPU only
  const size_t row = static_cast<size_t>(size) * 3;
  flip_.resize(row * size);
  {
    GlScope gl;
    mjr_setBuffer(mjFB_OFFSCREEN, &con_);
    mjr_render(viewport, &scene_, &con_);
    mjr_readPixels(flip_.data(), nullptr, viewport, &con_);
  }
  for (int y = 0; y < size; ++y)
    std::memcpy(rgb + y * row, flip_.data() + (size - 1 - y) * row, row);
}

}  // namespace sieve::sim
