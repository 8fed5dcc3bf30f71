// Data-parallel steps over ranks. See data_parallel.h.
#include "learn/data_parallel.h"

#include <algorithm>
#include <chrono>
#include <stdexcept>
#include <string>

#include "common/ranks.h"

namespace sieve::learn {

std::vector<std::pair<int, int>> batch_part_ranges(int B, int parts) {
  const int np = std::max(1, std::min(B, parts));
  std::vector<std::pair<int, int>> out;
  int off = 0;
  for (int t = 0; t < np; ++t) {
    const int len = B / np + (t < B % np ? 1 : 0);
    out.emplace_back(off, off + len);
    off += len;
  }
  return out;
}

void sum_part_grads(policy::Policy& pol, int parts, const std::vector<float>& mine, double* seconds) {
  const size_t n = pol.params().size();
  const auto t0 = std::chrono::steady_clock::now();
  const auto got = ranks::all_gather(std::string(reinterpret_cast<const char*>(mine.data()), mine.size() * sizeof(float)));
  if (seconds) *seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  float* g = pol.params().grad();
  for (int t = 0; t < parts; ++t) {
    const size_t r = static_cast<size_t>(t % ranks::size()), k = static_cast<size_t>(t / ranks::size());
    if (got[r].size() < (k + 1) * n * sizeof(float))
      throw std::runtime_error("rank " + std::to_string(r) + " sent too few gradients");
    const float* src = reinterpret_cast<const float*>(got[r].data()) + k * n;
    if (t == 0)
      std::copy_n(src, n, g);
    else
      for (size_t i = 0; i < n; ++i) g[i] += src[i];
  }
}

}  // namespace sieve::learn
