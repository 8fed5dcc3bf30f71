// Image codecs for the server; see image_codec.h.
#include "server/image_codec.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/base64.h"
#include "server/api_error.h"

namespace sieve::server {
namespace {

uint32_t be32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | uint32_t(p[3]);
}

}  // namespace

std::string base64_decode(std::string_view in, const std::string& what) {
  try {
    return sieve::base64_decode(in);
  } catch (const std::invalid_argument& e) {
    throw api_error(400, what + ": " + e.what());
  }
}

std::string base64_encode(std::string_view in) { return sieve::base64_encode(in); }

std::optional<ImageHeader> sniff_image(std::string_view bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (n >= 24 && std::equal(kPng, kPng + 8, p)) {
    if (std::string_view(bytes.data() + 12, 4) != "IHDR") return std::nullopt;
    uint32_t w = be32(p + 16), h = be32(p + 20);
    if (w > 0x7FFFFFFF || h > 0x7FFFFFFF) return std::nullopt;
    return ImageHeader{"png", int(w), int(h)};
  }
  if (n >= 4 && p[0] == 0xFF && p[1] == 0xD8) {
    size_t i = 2;
    while (i + 4 <= n) {
      if (p[i] != 0xFF) return std::nullopt;
      unsigned char m = p[i + 1];
      if (m == 0xFF) {  // fill byte
        ++i;
        continue;
      }
      if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // no length
        i += 2;
        continue;
      }
      size_t len = (size_t(p[i + 2]) << 8) | p[i + 3];
      if (len < 2) return std::nullopt;
      bool sof = (m >= 0xC0 && m <= 0xCF) && m != 0xC4 && m != 0xC8 && m != 0xCC;
      if (sof) {
        if (i + 9 > n || len < 7) return std::nullopt;
        int h = (p[i + 5] << 8) | p[i + 6], w = (p[i + 7] << 8) | p[i + 8];
        return ImageHeader{"jpeg", w, h};
      }
      if (m == 0xD9 || m == 0xDA) return std::nullopt;  // end or scan before any frame header
      i += 2 + len;
    }
  }
  return std::nullopt;
}

cv::Mat decode_image(std::string_view bytes, int max_side, const std::string& what) {
  auto hdr = sniff_image(bytes);
  if (!hdr) throw api_error(422, what + ": not a PNG or JPEG image (or a truncated header)");
  if (hdr->width <= 0 || hdr->height <= 0)
    throw api_error(422, what + ": image header gives an empty size");
  if (hdr->width > max_side || hdr->height > max_side)
    throw api_error(422, what + ": image is " + std::to_string(hdr->width) + "x" +
                             std::to_string(hdr->height) + ", larger than the limit of " +
                             std::to_string(max_side) + " pixels a side");
  cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8U,
              const_cast<char*>(bytes.data()));
  cv::Mat bgr;
  try {
    bgr = cv::imdecode(buf, cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    bgr.release();
  }
  if (bgr.empty()) throw api_error(422, what + ": the " + hdr->format + " data does not decode");
  if (bgr.cols != hdr->width || bgr.rows != hdr->height)
    throw api_error(422, what + ": decoded size differs from the header");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

cv::Mat raw_image(std::string_view bytes, int h, int w, int c, int max_side,
                  const std::string& what) {
  if (c != 3) throw api_error(422, what + ": raw images must have 3 channels (RGB), got " + std::to_string(c));
  if (h <= 0 || w <= 0) throw api_error(400, what + ": shape must be positive");
  if (h > max_side || w > max_side)
    throw api_error(422, what + ": image larger than the limit of " + std::to_string(max_side) +
                             " pixels a side");
  if (bytes.size() != size_t(h) * size_t(w) * 3)
    throw api_error(422, what + ": " + std::to_string(bytes.size()) + " bytes do not match shape [" +
                             std::to_string(h) + ", " + std::to_string(w) + ", 3]");
  cv::Mat m(h, w, CV_8UC3);
  std::memcpy(m.data, bytes.data(), bytes.size());
  return m;
}

}  // namespace sieve::server
