// POST /v1/render's renderer: first frames on one thread owning the GL state. See render_service.h.
#include "server/render_service.h"

#include <map>
#include <memory>
#include <opencv2/core.hpp>

#include "image/png.h"
#include "server/api_error.h"
#include "server/image_codec.h"
#include "sim/env.h"

namespace sieve::server {
namespace {

constexpr size_t kMaxCachedScenes = 8;

// The scenes loaded by the render thread (it alone touches them).
std::map<std::string, std::unique_ptr<sim::Env>>& scene_cache() {
  thread_local std::map<std::string, std::unique_ptr<sim::Env>> cache;
  return cache;
}

std::string png_of(const std::vector<uint8_t>& rgb, int size) {
  cv::Mat m(size, size, CV_8UC3, const_cast<uint8_t*>(rgb.data()));
  return image::encode_png(m);
}

RenderResult render_now(const std::string& task, uint64_t seed, const std::string& perturbation, int size) {
  sim::EnvConfig ec;
  ec.image_size = size;
  ec.perturb = sim::Perturbation::parse(perturbation);  // throws invalid_argument
  const std::string key = task + "|" + ec.perturb.to_string() + "|" + std::to_string(size);
  auto& cache = scene_cache();
  auto it = cache.find(key);
  if (it == cache.end()) {
    if (cache.size() >= kMaxCachedScenes) cache.clear();
    it = cache.emplace(key, std::make_unique<sim::Env>(task, ec)).first;  // throws for an unknown task
  }
  sim::Env& env = *it->second;
  const sim::Observation& obs = env.reset(seed);
  RenderResult r;
  r.task = task;
  r.perturbation = ec.perturb.to_string();
  r.instruction = env.instruction();
  r.seed = seed;
  r.size = size;
  r.front_png = png_of(obs.front, size);
  r.wrist_png = png_of(obs.wrist, size);
  r.state = obs.state;
  return r;
}

}  // namespace

RenderService::~RenderService() { stop(); }

std::future<RenderResult> RenderService::submit(const std::string& task, uint64_t seed,
                                                const std::string& perturbation, int size) {
  auto job = std::make_shared<std::packaged_task<RenderResult()>>(
      [=] { return render_now(task, seed, perturbation, size); });
  auto fut = job->get_future();
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (stopping_) throw api_error(503, "the server is shutting down", 1);
    if (queue_.size() >= max_queued_) throw api_error(429, "too many renders are waiting; retry shortly", 1);
    if (!thread_.joinable()) thread_ = std::thread([this] { loop(); });
    queue_.push_back([job] { (*job)(); });
  }
  cv_.notify_one();
  return fut;
}

void RenderService::stop() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void RenderService::loop() {
  for (;;) {
    std::function<void()> fn;
    {
      std::unique_lock<std::mutex> lk(mu_);
      cv_.wait(lk, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) break;  // stopping, nothing left
      fn = std::move(queue_.front());
      queue_.pop_front();
    }
    fn();  // packaged_task: exceptions go to the future
  }
  scene_cache().clear();  // destroy the scenes on the thread that made them
}

}  // namespace sieve::server
