// Base64 (RFC 4648); see base64.h.
#include "common/base64.h"

#include <cstdint>
#include <stdexcept>

namespace sieve {
namespace {

constexpr char kB64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

// Decoding table: 0..63 a digit ('-' and '_' too: the URL-safe alphabet), kWs whitespace,
// kPad '=', kBad anything else. A table lookup per byte instead of a chain of comparisons
// (the base64 of the camera images is most of an act request's bytes).
constexpr int8_t kWs = -2, kPad = -3, kBad = -1;
struct B64Table {
  int8_t v[256];
  constexpr B64Table() : v() {
    for (int i = 0; i < 256; ++i) v[i] = kBad;
    for (int i = 0; i < 64; ++i) v[static_cast<unsigned char>(kB64[i])] = static_cast<int8_t>(i);
    v[int{'-'}] = 62;
    v[int{'_'}] = 63;
    v[int{' '}] = v[int{'\n'}] = v[int{'\r'}] = v[int{'\t'}] = kWs;
    v[int{'='}] = kPad;
  }
};
constexpr B64Table kB64Table;

}  // namespace

std::string base64_decode(std::string_view in) {
  if (in.substr(0, 5) == "data:") {
    size_t comma = in.find(',');
    if (comma == std::string_view::npos || in.substr(0, comma).find(";base64") == std::string_view::npos)
      throw std::invalid_argument("a data URL must be base64 (data:<mime>;base64,...)");
    in.remove_prefix(comma + 1);
  }
  std::string out(in.size() / 4 * 3 + 3, '\0');
  char* o = out.data();
  uint32_t acc = 0;
  int bits = 0;
  size_t pad = 0;
  for (size_t i = 0; i < in.size(); ++i) {
    int v = kB64Table.v[static_cast<unsigned char>(in[i])];
    if (v >= 0 && pad == 0) {
      acc = (acc << 6) | static_cast<uint32_t>(v);
      bits += 6;
      if (bits >= 8) {
        bits -= 8;
        *o++ = static_cast<char>((acc >> bits) & 0xFF);
      }
    } else if (v == kWs) {
      continue;
    } else if (v == kPad) {
      ++pad;
    } else {
      throw std::invalid_argument("invalid base64 at byte " + std::to_string(i));
    }
  }
  out.resize(static_cast<size_t>(o - out.data()));
  if (pad > 2 || bits >= 6) throw std::invalid_argument("truncated base64");
  return out;
}

std::string base64_encode(std::string_view in) {
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    uint32_t v = (uint32_t(uint8_t(in[i])) << 16) | (uint32_t(uint8_t(in[i + 1])) << 8) |
                 uint32_t(uint8_t(in[i + 2]));
    out += kB64[(v >> 18) & 63];
    out += kB64[(v >> 12) & 63];
    out += kB64[(v >> 6) & 63];
    out += kB64[v & 63];
  }
  if (i < in.size()) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16;
    if (i + 1 < in.size()) v |= uint32_t(uint8_t(in[i + 1])) << 8;
    out += kB64[(v >> 18) & 63];
    out += kB64[(v >> 12) & 63];
    out += i + 1 < in.size() ? kB64[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

}  // namespace sieve
