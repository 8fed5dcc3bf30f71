// Typed errors that cross HTTP as {"error": {"code", "type", "message"}} with `code` as the
// HTTP status. Request parsing and validation throw ApiError; the one handler wrapper in
// server.cc turns it (and everything else) into the JSON body. Header-only, no state.
#pragma once
#include <stdexcept>
#include <string>

namespace sieve::server {

struct ApiError : std::runtime_error {
  int status;        // HTTP status, also the body's "code"
  std::string type;  // e.g. "invalid_request_error"
  int retry_after_s = 0;  // > 0: sent as Retry-After (429, 503)
  ApiError(int status_, std::string type_, const std::string& message, int retry_after = 0)
      : std::runtime_error(message), status(status_), type(std::move(type_)),
        retry_after_s(retry_after) {}
};

// The error type names used in bodies, by status.
inline const char* error_type_for(int status) {
  switch (status) {
    case 400: return "invalid_request_error";
    case 401: return "authentication_error";
    case 403: return "permission_error";
    case 404: return "not_found_error";
    case 405: return "method_not_allowed_error";
    case 413: return "payload_too_large_error";
    case 415: return "unsupported_media_type_error";
    case 422: return "unprocessable_input_error";
    case 429: return "queue_full_error";
    case 501: return "not_implemented_error";
    case 503: return "unavailable_error";
    case 504: return "timeout_error";
    default: return status >= 500 ? "server_error" : "invalid_request_error";
  }
}

inline ApiError api_error(int status, const std::string& message, int retry_after = 0) {
  return ApiError(status, error_type_for(status), message, retry_after);
}

}  // namespace sieve::server
