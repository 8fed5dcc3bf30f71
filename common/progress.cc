// Progress reporting: a redrawn bar on a terminal, periodic log lines otherwise. See progress.h.
#include "common/progress.h"

#include <unistd.h>

#include <cstdio>

namespace sieve {

Progress::Progress(std::string label, long total, bool quiet)
    : label_(std::move(label)), total_(total > 0 ? total : 1), quiet_(quiet) {
  tty_ = ::isatty(STDERR_FILENO) != 0;
  start_ = last_ = std::chrono::steady_clock::now();
}

Progress::~Progress() { finish(); }

void Progress::tick(long n, const std::string& note) {
  done_ += n;
  std::lock_guard<std::mutex> lock(mu_);
  if (!note.empty()) note_ = note;
  draw(false);
}

void Progress::draw(bool force) {
  if (quiet_) return;
  auto now = std::chrono::steady_clock::now();
  double since = std::chrono::duration<double>(now - last_).count();
  long d = done_.load();
  if (!force && since < (tty_ ? 0.1 : 5.0)) return;
  last_ = now;
  double el = std::chrono::duration<double>(now - start_).count();
  double rate = el > 0 ? d / el : 0;
  double eta = rate > 0 ? (total_ - d) / rate : 0;
  double frac = static_cast<double>(d) / total_;
  if (tty_) {
    const int width = 30;
    int fill = static_cast<int>(frac * width + 0.5);
    std::string bar(fill, '#');
    bar.resize(width, '.');
    std::fprintf(stderr, "\r%s [%s] %ld/%ld %5.1f%% %.1f/s eta %.0fs %s\x1b[K", label_.c_str(),
                 bar.c_str(), d, total_, 100 * frac, rate, eta, note_.c_str());
  } else {
    std::fprintf(stderr, "%s: %ld/%ld (%.1f%%) %.1f/s eta %.0fs %s\n", label_.c_str(), d, total_,
                 100 * frac, rate, eta, note_.c_str());
  }
  std::fflush(stderr);
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  draw(true);
  if (tty_ && !quiet_) std::fprintf(stderr, "\n");
}

}  // namespace sieve
