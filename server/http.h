// Small pieces of HTTP shared by the transport (server.cc) and the route handlers
// (routes.cc): JSON and error responses, the media type of a request, path matching.
// Stateless functions over httplib's request and response types.
#pragma once
#include <chrono>
#include <exception>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace sieve::server {

using Clock = std::chrono::steady_clock;

// Milliseconds from a to b.
inline double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// Sets status and the body {"error": {"code", "type", "message"}} (plus "request_id" when
// given, and Retry-After when retry_after > 0).
void send_error(httplib::Response& res, int status, const std::string& type, const std::string& msg,
                int retry_after = 0, const std::string& request_id = "");

// Sets status and a JSON body (invalid UTF-8 replaced, never thrown on).
void send_json(httplib::Response& res, const nlohmann::json& j, int status = 200);

// The request's Content-Type without parameters, lower-cased ("application/json").
std::string media_type(const httplib::Request& req);

// "/v1/evaluations/e-1/episodes" -> {"v1", "evaluations", "e-1", "episodes"}.
std::vector<std::string> path_segments(const std::string& path);

// Whether a route pattern matches a path, segment by segment: "{name}" matches one non-empty
// segment, a final "*" one or more; a pattern without either must equal the path.
bool path_matches(const std::string& pattern, const std::string& path);

// An id for a request that failed inside the server: the client's X-Request-Id when it is
// short and printable, else "r<process start>-<sequence>", unique within a run.
std::string request_id_of(const httplib::Request& req);

// A 500 for an error of the server's own: the details (what) go to stderr as one JSON line
// under a request id; the client gets the id (body and X-Request-Id), not the details.
void send_internal_error(const httplib::Request& req, httplib::Response& res, const std::string& route,
                         const std::string& what);

// Answers an exception that left a handler: an ApiError with its own status, type and
// Retry-After; anything else (std::invalid_argument and json errors included: a request's own
// parse errors are ApiErrors by the time they get here) with send_internal_error.
void send_exception(const httplib::Request& req, httplib::Response& res, const std::string& route,
                    std::exception_ptr error);

}  // namespace sieve::server
