// Offscreen RGB rendering of MuJoCo scenes through OSMesa (software GL, no display needed).
// Each thread owns one OSMesa context, created on first use; a Renderer owns MuJoCo's GL
// resources for one model and must be created, used and destroyed on the same thread.
// The sequence follows MuJoCo's record.cc: make the context current, mjv_updateScene,
// mjr_render into the offscreen buffer, mjr_readPixels, flip the rows once.
// A Renderer made inside a RenderInWorkerProcess scope (render_process.h) renders the same
// pixels in this thread's worker process instead, so that threads render in parallel.
#pragma once
#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <vector>

namespace sieve::sim {

class RemoteScene;

class Renderer {
 public:
  // Uploads the model's meshes and textures. Not thread-safe: one thread per Renderer.
  explicit Renderer(const mjModel* m);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders fixed camera `cam_id` at size x size into rgb (size*size*3 bytes, top row first).
  // size must not exceed max_size(). Reads model fields each call, so lights, materials and
  // cameras edited in the model since the last call are honoured.
  void render(const mjModel* m, mjData* d, int cam_id, int size, uint8_t* rgb);
  // The same for n cameras of one state (one round trip to a worker process).
  void render(const mjModel* m, mjData* d, const int* cam_ids, uint8_t* const* rgb, int n, int size);

  // Largest square frame the offscreen buffer holds (the scene's offwidth/offheight).
  int max_size() const { return max_size_; }

 private:
  mjvScene scene_;
  mjvOption opt_;
  mjvCamera cam_;
  mjrContext con_;
  int max_size_ = 0;
  std::vector<uint8_t> flip_;
  std::unique_ptr<RemoteScene> remote_;  // set: every call goes to the worker process
};

}  // namespace sieve::sim
