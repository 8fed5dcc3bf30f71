// Progress reporting for long work: a redrawn bar on a terminal, periodic log lines
// otherwise (pipes, CI). Thread-safe: workers call tick() from any thread.
#pragma once
#include <atomic>
#include <chrono>
#include <mutex>
#include <string>

namespace sieve {

class Progress {
 public:
  // total: units of work expected; label: what is counted ("episodes").
  Progress(std::string label, long total, bool quiet = false);
  ~Progress();
  // Adds n finished units; `note` replaces the trailing text (e.g. "12/13 ok").
  void tick(long n = 1, const std::string& note = "");
  // Prints the final line; safe to call more than once.
  void finish();
  long done() const { return done_.load(); }

 private:
  void draw(bool force);
  std::string label_;
  long total_;
  bool quiet_, tty_, finished_ = false;
  std::atomic<long> done_{0};
  std::string note_;
  std::mutex mu_;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace sieve
