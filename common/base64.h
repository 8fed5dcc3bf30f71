// Base64 (RFC 4648) for the wire formats Sieve speaks as a server and as a client: images in
// act requests, json-numpy arrays. Pure functions: thread-safe.
#pragma once
#include <string>
#include <string_view>

namespace sieve {

// Standard base64 ('=' padding optional, ASCII whitespace ignored, the URL-safe digits '-'
// and '_' accepted, an optional "data:<mime>;base64," prefix skipped). Throws
// std::invalid_argument ("invalid base64 at byte 12", "truncated base64") on any other input.
std::string base64_decode(std::string_view in);
std::string base64_encode(std::string_view in);

}  // namespace sieve
