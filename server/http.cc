// JSON and error responses, media types and route-pattern matching. See http.h.
#include "server/http.h"

#include <httplib.h>

#include <atomic>
#include <cctype>
#include <chrono>
#include <cstdio>

#include "server/api_error.h"

namespace sieve::server {

using nlohmann::json;

void send_error(httplib::Response& res, int status, const std::string& type, const std::string& msg,
                int retry_after, const std::string& request_id) {
  res.status = status;
  json err = {{"code", status}, {"type", type}, {"message", msg}};
  if (!request_id.empty()) err["request_id"] = request_id;
  res.set_content(json{{"error", err}}.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
  if (retry_after > 0) res.set_header("Retry-After", std::to_string(retry_after));
}

void send_json(httplib::Response& res, const json& j, int status) {
  res.status = status;
  res.set_content(j.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

std::string media_type(const httplib::Request& req) {
  std::string ct = req.get_header_value("Content-Type");
  size_t semi = ct.find(';');
  if (semi != std::string::npos) ct = ct.substr(0, semi);
  while (!ct.empty() && ct.back() == ' ') ct.pop_back();
  for (auto& c : ct) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ct;
}

std::vector<std::string> path_segments(const std::string& path) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i < path.size()) {
    size_t j = path.find('/', i);
    if (j == std::string::npos) j = path.size();
    if (j > i) out.push_back(path.substr(i, j - i));
    i = j + 1;
  }
  return out;
}

bool path_matches(const std::string& pattern, const std::string& path) {
  if (pattern.find('{') == std::string::npos && pattern.find('*') == std::string::npos) return pattern == path;
  if (path.find("//") != std::string::npos || (path.size() > 1 && path.back() == '/')) return false;
  auto p = path_segments(pattern), q = path_segments(path);
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i] == "*" && i + 1 == p.size()) return q.size() > i;
    if (i >= q.size()) return false;
    if (p[i].front() == '{') continue;
    if (p[i] != q[i]) return false;
  }
  return p.size() == q.size();
}

std::string request_id_of(const httplib::Request& req) {
  std::string given = req.get_header_value("X-Request-Id");
  bool ok = !given.empty() && given.size() <= 64;
  for (char c : given) ok = ok && c > 0x20 && c < 0x7f;
  if (ok) return given;
  static const long long start = std::chrono::duration_cast<std::chrono::seconds>(
                                     std::chrono::system_clock::now().time_since_epoch()).count();
  static std::atomic<unsigned long long> seq{0};
  char buf[48];
  std::snprintf(buf, sizeof buf, "r%llx-%llu", start, ++seq);
  return buf;
}

void send_internal_error(const httplib::Request& req, httplib::Response& res, const std::string& route,
                         const std::string& what) {
  const std::string id = request_id_of(req);
  std::fprintf(stderr, "%s\n",
               json{{"level", "error"}, {"request_id", id}, {"method", req.method}, {"route", route},
                    {"error", what}}
                   .dump(-1, ' ', false, json::error_handler_t::replace)
                   .c_str());
  res.headers.erase("X-Request-Id");  // a handler's own (act echoes the body's request_id)
  res.headers.erase("X-Sieve-Kept");
  res.set_header("X-Request-Id", id);
  send_error(res, 500, "server_error", "internal server error; the server log has the details under request id " + id,
             0, id);
}

void send_exception(const httplib::Request& req, httplib::Response& res, const std::string& route,
                    std::exception_ptr error) {
  try {
    std::rethrow_exception(error);
  } catch (const ApiError& e) {
    send_error(res, e.status, e.type, e.what(), e.retry_after_s);
  } catch (const std::exception& e) {
    send_internal_error(req, res, route, e.what());
  } catch (...) {
    send_internal_error(req, res, route, "an exception of unknown type");
  }
}

}  // namespace sieve::server
