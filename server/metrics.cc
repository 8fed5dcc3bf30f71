// Prometheus text exposition; see metrics.h.
#include "server/metrics.h"

#include <cmath>
#include <cstdio>

namespace sieve::server {
namespace {

const std::vector<double> kLatencyBounds = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                            0.1,    0.25,  0.5,    1,     2.5,  5,     10};

std::string num(double v) {
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace

void Histogram::observe(double v) {
  size_t i = 0;
  while (i < bounds_.size() && v > bounds_[i]) ++i;
  ++counts_[i];
  sum_ += v;
  ++total_;
}

void Histogram::render(std::string& out, const std::string& name, const std::string& labels) const {
  uint64_t cum = 0;
  const std::string sep = labels.empty() ? "" : ",";
  for (size_t i = 0; i <= bounds_.size(); ++i) {
    cum += counts_[i];
    out += name + "_bucket{" + labels + sep + "le=\"" +
           (i < bounds_.size() ? num(bounds_[i]) : std::string("+Inf")) + "\"} " +
           std::to_string(cum) + "\n";
  }
  const std::string l = labels.empty() ? "" : "{" + labels + "}";
  out += name + "_sum" + l + " " + num(sum_) + "\n";
  out += name + "_count" + l + " " + std::to_string(total_) + "\n";
}

Metrics::Metrics()
    : batch_({1, 2, 4, 8, 16, 32, 64}), kept_({1, 8, 16, 32, 48, 64, 96, 128, 256}), job_claim_(kLatencyBounds) {
  // The counters the server raises, at 0 from the start: a rate() over a counter that
  // appears only on its first event misses that event.
  for (const char* name : {"queue_full", "inference_errors", "auth_failures", "job_units_finished", "job_units_freed",
                           "job_episodes_duplicate"})
    events_[name] = 0;
}

void Metrics::request(const std::string& route, const std::string& method, int status,
                      double seconds) {
  std::lock_guard<std::mutex> lk(mu_);
  ++requests_[route + "\t" + method + "\t" + std::to_string(status)];
  http_latency_.try_emplace(route, kLatencyBounds).first->second.observe(seconds);
}

void Metrics::job_claim(double seconds) {
  std::lock_guard<std::mutex> lk(mu_);
  job_claim_.observe(seconds);
}

void Metrics::stage(const std::string& s, double seconds) {
  std::lock_guard<std::mutex> lk(mu_);
  stages_.try_emplace(s, kLatencyBounds).first->second.observe(seconds);
}

void Metrics::batch(int size) {
  std::lock_guard<std::mutex> lk(mu_);
  batch_.observe(size);
}

void Metrics::kept_tokens(int k) {
  std::lock_guard<std::mutex> lk(mu_);
  kept_.observe(k);
}

void Metrics::event(const std::string& name) {
  std::lock_guard<std::mutex> lk(mu_);
  ++events_[name];
}

void Metrics::gauge(const std::string& name, const std::string& help, std::function<double()> fn) {
  std::lock_guard<std::mutex> lk(mu_);
  gauges_.push_back({name, help, std::move(fn)});
}

std::string Metrics::render() const {
  std::string out;
  std::lock_guard<std::mutex> lk(mu_);
  out += "# HELP sieve_http_requests_total HTTP requests answered, by route, method and status.\n";
  out += "# TYPE sieve_http_requests_total counter\n";
  for (auto& [key, n] : requests_) {
    size_t a = key.find('\t'), b = key.find('\t', a + 1);
    out += "sieve_http_requests_total{route=\"" + key.substr(0, a) + "\",method=\"" +
           key.substr(a + 1, b - a - 1) + "\",status=\"" + key.substr(b + 1) + "\"} " +
           std::to_string(n) + "\n";
  }
  out += "# HELP sieve_http_request_duration_seconds Time from routing to response, by route.\n";
  out += "# TYPE sieve_http_request_duration_seconds histogram\n";
  for (auto& [route, h] : http_latency_)
    h.render(out, "sieve_http_request_duration_seconds", "route=\"" + route + "\"");
  out += "# HELP sieve_act_stage_seconds Latency of act requests by stage (queue, decode, forward, total).\n";
  out += "# TYPE sieve_act_stage_seconds histogram\n";
  for (auto& [s, h] : stages_) h.render(out, "sieve_act_stage_seconds", "stage=\"" + s + "\"");
  out += "# HELP sieve_batch_size Requests per model execution (dynamic batching).\n";
  out += "# TYPE sieve_batch_size histogram\n";
  batch_.render(out, "sieve_batch_size", "");
  out += "# HELP sieve_kept_tokens Visual tokens kept per act request.\n";
  out += "# TYPE sieve_kept_tokens histogram\n";
  kept_.render(out, "sieve_kept_tokens", "");
  out += "# HELP sieve_job_claim_seconds Time to claim one evaluation-job work unit from the job store.\n";
  out += "# TYPE sieve_job_claim_seconds histogram\n";
  job_claim_.render(out, "sieve_job_claim_seconds", "");
  for (auto& [name, n] : events_) {
    out += "# HELP sieve_" + name + "_total Count of " + name + " events.\n";
    out += "# TYPE sieve_" + name + "_total counter\n";
    out += "sieve_" + name + "_total " + std::to_string(n) + "\n";
  }
  for (auto& g : gauges_) {
    out += "# HELP " + g.name + " " + g.help + "\n";
    out += "# TYPE " + g.name + " gauge\n";
    out += g.name + " " + num(g.fn()) + "\n";
  }
  return out;
}

}  // namespace sieve::server
