// Image bytes in and out of the server: base64, PNG/JPEG header sniffing (dimensions read
// from the header before any decoding, so a 20000x20000 PNG costs nothing), bounded decoding
// to RGB through OpenCV, PNG encoding. Pure functions: thread-safe.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

namespace sieve::server {

// Standard base64 (RFC 4648, '=' padding optional, ASCII whitespace ignored, an optional
// "data:<mime>;base64," prefix skipped). Throws ApiError 400 naming `what` on any other byte.
std::string base64_decode(std::string_view in, const std::string& what);
std::string base64_encode(std::string_view in);

struct ImageHeader {
  std::string format;  // "png" | "jpeg"
  int width = 0, height = 0;
};

// Reads the format and size from the first bytes; nullopt if not a PNG or JPEG header
// (or a truncated one).
std::optional<ImageHeader> sniff_image(std::string_view bytes);

// Decodes a PNG or JPEG to an RGB 8-bit image (rows top first). Throws ApiError 422 naming
// `what` if the header is not PNG/JPEG, a side exceeds max_side (checked on the header,
// before decoding), the data does not decode, or the decoded size differs from the header.
cv::Mat decode_image(std::string_view bytes, int max_side, const std::string& what);

// Raw interleaved uint8 pixels of shape (h, w, 3) as an RGB image (copied). Throws ApiError
// (400 shape, 422 size) if bytes.size() != h*w*3 or a side exceeds max_side.
cv::Mat raw_image(std::string_view bytes, int h, int w, int c, int max_side, const std::string& what);

}  // namespace sieve::server
