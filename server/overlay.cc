#include "server/overlay.h"

#include <opencv2/imgproc.hpp>

namespace sieve::server {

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

}  // namespace sieve::server
