// PNG encoding through OpenCV, with the file written atomically. See png.h.
#include "image/png.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <stdexcept>
#include <vector>

#include "common/files.h"

namespace sieve::image {

std::string encode_png(const cv::Mat& img, PixelOrder order) {
  cv::Mat bgr;
  if (order == PixelOrder::kRgb) cv::cvtColor(img, bgr, cv::COLOR_RGB2BGR);
  else bgr = img;
  std::vector<uchar> out;
  if (!cv::imencode(".png", bgr, out)) throw std::runtime_error("PNG encoding failed");
  return std::string(out.begin(), out.end());
}

void write_png(const std::string& path, const cv::Mat& img, PixelOrder order) {
  write_file_atomic(path, encode_png(img, order));
}

}  // namespace sieve::image
