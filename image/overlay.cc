// The kept-patch overlay and the side-by-side canvas of the views. See overlay.h.
#include "image/overlay.h"

#include <opencv2/imgproc.hpp>

namespace sieve::image {

constexpr int kGap = 4;  // white pixels between the views

void draw_kept_patches(cv::Mat& view, const char* kept, int side) {
  const int pw = view.cols / side, ph = view.rows / side;
  for (int py = 0; py < side; ++py)
    for (int px = 0; px < side; ++px) {
      cv::Rect rc(px * pw, py * ph, pw, ph);
      if (!kept[py * side + px]) {
        cv::Mat roi = view(rc);
        roi = roi * 0.25;  // dim dropped patches
      } else {
        cv::rectangle(view, rc, cv::Scalar(255, 200, 0), 1);  // RGB: amber outline
      }
    }
}

cv::Mat kept_patch_canvas(const std::vector<const uint8_t*>& views, int size, int scale, int side,
                          const std::vector<int>* kept) {
  const int V = static_cast<int>(views.size()), big = size * scale, P = side * side;
  cv::Mat canvas(big, V * big + (V - 1) * kGap, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<char> flags;
  if (kept) {
    flags.assign(static_cast<size_t>(V) * P, 0);
    for (int i : *kept)
      if (i >= 0 && i < V * P) flags[static_cast<size_t>(i)] = 1;
  }
  for (int v = 0; v < V; ++v) {
    cv::Mat view(size, size, CV_8UC3, const_cast<uint8_t*>(views[static_cast<size_t>(v)]));
    cv::Mat roi = canvas(cv::Rect(v * (big + kGap), 0, big, big));
    if (scale == 1) view.copyTo(roi);
    else cv::resize(view, roi, roi.size(), 0, 0, cv::INTER_NEAREST);
    if (kept) draw_kept_patches(roi, flags.data() + static_cast<size_t>(v) * P, side);
  }
  return canvas;
}

}  // namespace sieve::image
