// PNG encoding of 8-bit three-channel images, the one encoder every PNG Sieve writes goes
// through (API responses, renders, trace frames, plots). OpenCV's imgcodecs underneath.
#pragma once
#include <opencv2/core.hpp>
#include <string>

namespace sieve::image {

// Channel order of a cv::Mat handed to the encoder: Sieve's images are RGB (as rendered and
// as the API carries them); OpenCV's drawing code (the plots) works in BGR.
enum class PixelOrder { kRgb, kBgr };

// PNG bytes of an 8-bit, three-channel image. Throws std::runtime_error if encoding fails.
std::string encode_png(const cv::Mat& img, PixelOrder order = PixelOrder::kRgb);

// Encodes img and writes it to path atomically (temporary name, then rename).
void write_png(const std::string& path, const cv::Mat& img, PixelOrder order = PixelOrder::kRgb);

}  // namespace sieve::image
