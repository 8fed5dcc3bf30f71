// POST /v1/render: a task's first frame (front and wrist) for a seed and a perturbation, as
// PNGs of the size the policy takes, for the dashboard's try-it panel. MuJoCo and OSMesa
// state are thread-affine, so every render runs on one dedicated thread (started on first
// use) behind a small queue; the scenes it loaded stay cached there.
//
// Thread-safety: submit() and stop() may be called from any thread.
#pragma once
#include <array>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <future>
#include <mutex>
#include <string>
#include <thread>

namespace sieve::server {

struct RenderResult {
  std::string task, perturbation, instruction;
  uint64_t seed = 0;
  int size = 0;
  std::string front_png, wrist_png;
  std::array<float, 4> state{};  // the end-effector state /v1/act takes
};

class RenderService {
 public:
  explicit RenderService(size_t max_queued = 8) : max_queued_(max_queued) {}
  ~RenderService();  // stop()
  RenderService(const RenderService&) = delete;
  RenderService& operator=(const RenderService&) = delete;

  // Queues one render. Throws ApiError 429 when max_queued wait, 503 after stop(). The
  // future rethrows the render's errors (std::invalid_argument for an unknown task or a bad
  // perturbation).
  std::future<RenderResult> submit(const std::string& task, uint64_t seed, const std::string& perturbation,
                                   int size);
  void stop();

 private:
  void loop();
  size_t max_queued_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace sieve::server
