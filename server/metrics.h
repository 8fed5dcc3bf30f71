// Prometheus metrics of the server, rendered in the text exposition format (0.0.4):
// counters and histograms owned here, gauges read through callbacks at scrape time.
// Reading never resets anything. Thread-safe: every method may be called concurrently.
#pragma once
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

namespace sieve::server {

class Histogram {
 public:
  explicit Histogram(std::vector<double> bounds) : bounds_(std::move(bounds)), counts_(bounds_.size() + 1) {}
  void observe(double v);
  // Appends the _bucket/_sum/_count lines of `name` with `labels` (e.g. `stage="forward"`).
  void render(std::string& out, const std::string& name, const std::string& labels) const;
  uint64_t count() const { return total_; }

 private:
  std::vector<double> bounds_;
  std::vector<uint64_t> counts_;  // per bucket, not cumulative; last = +Inf
  double sum_ = 0;
  uint64_t total_ = 0;
};

class Metrics {
 public:
  Metrics();
  // One HTTP request finished. `route` is the route-table pattern ("unmatched" otherwise).
  void request(const std::string& route, const std::string& method, int status, double seconds);
  // Per-stage latency of an act request: stage in queue | decode | forward | total.
  void stage(const std::string& stage, double seconds);
  void batch(int size);          // one model execution of `size` requests
  void kept_tokens(int k);       // visual tokens kept by one request
  void event(const std::string& name);  // a named counter (sieve_<name>_total), e.g. queue_full
  void job_claim(double seconds);       // one work unit claimed from the job store
  // A gauge computed at scrape time.
  void gauge(const std::string& name, const std::string& help, std::function<double()> fn);
  std::string render() const;

 private:
  mutable std::mutex mu_;
  std::map<std::string, uint64_t> requests_;  // key: route\tmethod\tstatus
  std::map<std::string, Histogram> http_latency_;  // by route
  std::map<std::string, Histogram> stages_;
  Histogram batch_, kept_, job_claim_;
  std::map<std::string, uint64_t> events_;
  struct Gauge {
    std::string name, help;
    std::function<double()> fn;
  };
  std::vector<Gauge> gauges_;
};

}  // namespace sieve::server
