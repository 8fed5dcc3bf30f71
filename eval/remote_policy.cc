// A remote policy server as a simulator controller; see remote_policy.h.
#include "eval/remote_policy.h"

#include <httplib.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstring>
#include <thread>

#include "common/base64.h"
#include "sim/env.h"

namespace sieve::eval {

using nlohmann::json;

namespace {

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t") - b + 1);
}

// At most n bytes of an answer, printable, for an error message.
std::string snippet(const std::string& body, size_t n = 160) {
  std::string s;
  for (char c : body.substr(0, n)) s += std::isprint(static_cast<unsigned char>(c)) ? c : ' ';
  return body.size() > n ? s + "..." : s;
}

json numpy_array(const std::string& bytes, const char* dtype, std::vector<int> shape) {
  return json{{"__numpy__", base64_encode(bytes)}, {"dtype", dtype}, {"shape", std::move(shape)}};
}

// A json-numpy float array, or plain numbers, as rows of floats (a 1-D array is one row).
std::vector<std::vector<float>> float_rows(const json& j) {
  std::vector<std::vector<float>> rows;
  if (j.is_object() && j.contains("__numpy__")) {
    const std::string dtype = j.value("dtype", "");
    std::vector<int> shape = j.at("shape").get<std::vector<int>>();
    const std::string bytes = base64_decode(j.at("__numpy__").get<std::string>());
    const size_t w = dtype == "<f4" || dtype == "float32" ? 4 : dtype == "<f8" || dtype == "float64" ? 8 : 0;
    if (!w) throw std::invalid_argument("a json-numpy action of dtype '" + dtype + "' (expected <f4 or <f8)");
    if (shape.empty() || shape.size() > 2) throw std::invalid_argument("a json-numpy action must be 1-D or 2-D");
    const size_t cols = static_cast<size_t>(shape.back());
    const size_t n = shape.size() == 2 ? static_cast<size_t>(shape[0]) : 1;
    if (bytes.size() != n * cols * w) throw std::invalid_argument("a json-numpy action's bytes do not match its shape");
    for (size_t r = 0; r < n; ++r) {
      std::vector<float> row(cols);
      for (size_t c = 0; c < cols; ++c) {
        const char* p = bytes.data() + (r * cols + c) * w;
        if (w == 4) {
          std::memcpy(&row[c], p, 4);
        } else {
          double d;
          std::memcpy(&d, p, 8);
          row[c] = static_cast<float>(d);
        }
      }
      rows.push_back(std::move(row));
    }
    return rows;
  }
  if (j.is_array() && !j.empty() && j[0].is_number()) {
    rows.emplace_back();
    for (const auto& x : j) rows.back().push_back(x.get<float>());
    return rows;
  }
  if (j.is_array() && !j.empty()) {
    for (const auto& r : j) {
      auto sub = float_rows(r);
      if (sub.size() != 1) throw std::invalid_argument("an action chunk's rows must be 1-D");
      rows.push_back(std::move(sub[0]));
    }
    return rows;
  }
  throw std::invalid_argument("no action in the answer (expected a json-numpy array or a list of numbers)");
}

}  // namespace

ActionMap parse_action_map(const std::string& name) {
  if (name == "auto") return ActionMap::kAuto;
  if (name == "sieve") return ActionMap::kSieve;
  if (name == "xyz-rpy-grip") return ActionMap::kXyzRpyGrip;
  if (name == "xyz-rpy-grip01") return ActionMap::kXyzRpyGrip01;
  if (name == "xyz-rpy-closegrip") return ActionMap::kXyzRpyCloseGrip;
  throw std::invalid_argument("unknown action map '" + name +
                              "' (choose auto, sieve, xyz-rpy-grip, xyz-rpy-grip01 or xyz-rpy-closegrip)");
}

std::string action_map_name(ActionMap m) {
  switch (m) {
    case ActionMap::kAuto: return "auto";
    case ActionMap::kSieve: return "sieve";
    case ActionMap::kXyzRpyGrip: return "xyz-rpy-grip";
    case ActionMap::kXyzRpyGrip01: return "xyz-rpy-grip01";
    case ActionMap::kXyzRpyCloseGrip: return "xyz-rpy-closegrip";
  }
  return "auto";
}

std::array<float, 4> map_action(const std::vector<float>& a, ActionMap m) {
  if (m == ActionMap::kAuto) {
    if (a.size() == 4) m = ActionMap::kSieve;
    else if (a.size() == 7) m = ActionMap::kXyzRpyGrip01;
    else
      throw std::invalid_argument("the policy answered " + std::to_string(a.size()) +
                                  "-D actions; Sieve maps 4-D (dx, dy, dz, grip) and 7-D (dx, dy, dz, roll, "
                                  "pitch, yaw, grip) ones: name the mapping with --action-map");
  }
  const size_t want = m == ActionMap::kSieve ? 4 : 7;
  if (a.size() != want)
    throw std::invalid_argument("the policy answered " + std::to_string(a.size()) + "-D actions, but the action map '" +
                                action_map_name(m) + "' takes " + std::to_string(want) + "-D ones");
  for (float x : a)
    if (!std::isfinite(x)) throw std::invalid_argument("the policy answered a non-finite action");
  std::array<float, 4> out{a[0], a[1], a[2], 0.f};
  switch (m) {
    case ActionMap::kSieve: out[3] = a[3]; break;
    case ActionMap::kXyzRpyGrip: out[3] = a[6]; break;
    case ActionMap::kXyzRpyGrip01: out[3] = 2.f * a[6] - 1.f; break;
    case ActionMap::kXyzRpyCloseGrip: out[3] = -a[6]; break;
    case ActionMap::kAuto: break;
  }
  return out;
}

void RemotePolicy::validate() const {
  parse_policy_url(url);
  if (timeout_ms < 1 || timeout_ms > 600000) throw std::invalid_argument("the policy timeout must be 1..600000 ms");
  if (retries < 0 || retries > 10) throw std::invalid_argument("policy retries must be 0..10");
  if (backoff_ms < 0 || backoff_ms > 60000) throw std::invalid_argument("the policy back-off must be 0..60000 ms");
  if (image_size < 0 || image_size > 512) throw std::invalid_argument("the image size must be 1..512 (0: the remote's)");
  if (max_consecutive_errors < 1) throw std::invalid_argument("max consecutive policy errors must be >= 1");
  if (headers.size() > 32) throw std::invalid_argument("at most 32 policy headers");
}

std::string PolicyUrl::origin() const { return scheme + "://" + host + ":" + std::to_string(port); }

PolicyUrl parse_policy_url(const std::string& url) {
  PolicyUrl u;
  const auto sep = url.find("://");
  if (sep == std::string::npos) throw std::invalid_argument("the policy URL '" + public_url(url) + "' has no scheme (write http://host:port)");
  u.scheme = lower(url.substr(0, sep));
  if (u.scheme != "http" && u.scheme != "https")
    throw std::invalid_argument("the policy URL must be http:// or https://, not " + u.scheme + "://");
  std::string rest = url.substr(sep + 3);
  const auto q = rest.find('?');
  if (q != std::string::npos) {
    u.query = rest.substr(q + 1);
    rest = rest.substr(0, q);
  }
  if (rest.find('#') != std::string::npos) throw std::invalid_argument("the policy URL must not have a fragment");
  const auto slash = rest.find('/');
  std::string authority = rest.substr(0, slash);
  u.path = slash == std::string::npos ? "" : rest.substr(slash);
  while (!u.path.empty() && u.path.back() == '/') u.path.pop_back();
  if (authority.find('@') != std::string::npos)
    throw std::invalid_argument("the policy URL must not carry user info (send credentials with a header)");
  u.port = u.scheme == "https" ? 443 : 80;
  if (!authority.empty() && authority[0] == '[') {
    const auto close = authority.find(']');
    if (close == std::string::npos) throw std::invalid_argument("the policy URL has an unclosed IPv6 address");
    u.host = authority.substr(1, close - 1);
    authority = authority.substr(close + 1);
    if (!authority.empty() && authority[0] != ':') throw std::invalid_argument("the policy URL's host is malformed");
    if (!authority.empty()) authority = authority.substr(1);
    else authority = "";
    if (!authority.empty()) {
      u.port = -1;
      try { u.port = std::stoi(authority); } catch (...) {}
    }
  } else {
    const auto colon = authority.find(':');
    u.host = authority.substr(0, colon);
    if (colon != std::string::npos) {
      const std::string p = authority.substr(colon + 1);
      u.port = -1;
      if (!p.empty() && p.size() <= 5 && std::all_of(p.begin(), p.end(), ::isdigit)) u.port = std::stoi(p);
    }
  }
  u.host = lower(u.host);
  if (u.host.empty()) throw std::invalid_argument("the policy URL has no host");
  for (char c : u.host)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == ':'))
      throw std::invalid_argument("the policy URL's host '" + u.host + "' has a character hosts do not have");
  if (u.port < 1 || u.port > 65535) throw std::invalid_argument("the policy URL's port must be 1..65535");
  return u;
}

std::string public_url(const std::string& url) {
  std::string s = url.substr(0, url.find_first_of("?#"));
  const auto sep = s.find("://");
  const auto at = s.find('@', sep == std::string::npos ? 0 : sep + 3);
  const auto slash = s.find('/', sep == std::string::npos ? 0 : sep + 3);
  if (sep != std::string::npos && at != std::string::npos && (slash == std::string::npos || at < slash))
    s = s.substr(0, sep + 3) + s.substr(at + 1);
  return s;
}

std::pair<std::string, std::string> parse_header_line(const std::string& line) {
  const auto colon = line.find(':');
  if (colon == std::string::npos || colon == 0) throw std::invalid_argument("a policy header must read 'Name: value'");
  std::string name = trim(line.substr(0, colon)), value = trim(line.substr(colon + 1));
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_'))
      throw std::invalid_argument("the policy header name '" + name + "' has a character header names do not have");
  for (char c : value)
    if (c == '\r' || c == '\n' || c == '\0') throw std::invalid_argument("the policy header '" + name + "' has a line break");
  static const char* forbidden[] = {"host", "content-length", "content-type", "transfer-encoding", "connection"};
  for (const char* f : forbidden)
    if (lower(name) == f) throw std::invalid_argument("the policy header '" + name + "' is set by Sieve itself");
  return {name, value};
}

json describe_remote(const RemotePolicy& p) {
  json names = json::array();
  for (const auto& [k, v] : p.headers) names.push_back(k);
  json j{{"url", public_url(p.url)},
         {"protocol", p.protocol == RemoteProtocol::kSieve ? "sieve" : "openvla"},
         {"header_names", names},
         {"timeout_ms", p.timeout_ms},
         {"retries", p.retries},
         {"action_map", action_map_name(p.action_map)},
         {"max_consecutive_errors", p.max_consecutive_errors}};
  if (p.image_size) j["image_size"] = p.image_size;
  if (p.protocol == RemoteProtocol::kOpenVla) j["oft"] = p.openvla_oft;
  if (!p.unnorm_key.empty()) j["unnorm_key"] = p.unnorm_key;
  return j;
}

// One route of a policy server: a kept-alive client with the policy's timeouts and headers,
// the request target (path and the URL's query) and the URL shown in messages (without it).
struct RemoteConnection {
  RemoteConnection(const RemotePolicy& p, const std::string& route)
      : p(p), u(parse_policy_url(p.url)), cli(u.origin()) {
    const auto t = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::milliseconds(p.timeout_ms));
    cli.set_connection_timeout(t);
    cli.set_read_timeout(t);
    cli.set_write_timeout(t);
    cli.set_follow_location(false);
    cli.set_keep_alive(true);
    // A request is sent in two writes (headers, body): without TCP_NODELAY, Nagle's algorithm
    // holds the body until the server's delayed ACK, about 40 ms on Linux, per decision.
    cli.set_tcp_nodelay(true);
    for (const auto& [k, v] : p.headers) headers.emplace(k, v);
    target = u.path + route + (u.query.empty() ? "" : "?" + u.query);
    shown = public_url(p.url);
    while (!shown.empty() && shown.back() == '/') shown.pop_back();
    shown += route;
  }
  // One call (GET when body is empty, else POST of JSON) with the policy's retries and
  // back-off; PolicyCallError after the last try.
  std::string call(const std::string& body, RemoteStats& stats);

  const RemotePolicy p;
  PolicyUrl u;
  httplib::Client cli;
  httplib::Headers headers;
  std::string target, shown;
};

std::string RemoteConnection::call(const std::string& body, RemoteStats& stats) {
  std::string last;
  for (int attempt = 0; attempt <= p.retries; ++attempt) {
    if (attempt > 0) {
      ++stats.retries;
      std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<long long>(p.backoff_ms) << (attempt - 1)));
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto res = body.empty() ? cli.Get(target, headers) : cli.Post(target, headers, body, "application/json");
    if (!res) {
      const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count();
      if (ms >= p.timeout_ms * 9 / 10)
        last = "no answer from " + shown + " within " + std::to_string(p.timeout_ms) + " ms";
      else
        last = "no answer from " + shown + " (" + httplib::to_string(res.error()) + ")";
      continue;
    }
    if (res->status == 200) {
      ++stats.calls;
      stats.call_us += std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0).count();
      return std::move(res->body);
    }
    if (res->status >= 300 && res->status < 400) {
      last = shown + " answered a redirect (HTTP " + std::to_string(res->status) + "), which Sieve does not follow";
      break;
    }
    last = shown + " answered HTTP " + std::to_string(res->status) + ": " + snippet(res->body);
    if (res->status != 408 && res->status != 429 && res->status < 500) break;  // the request is wrong: no retry
  }
  ++stats.failures;
  throw PolicyCallError(last);
}

RemoteInfo probe_remote(const RemotePolicy& p) {
  RemoteInfo info;
  if (p.image_size) info.image_size = p.image_size;
  if (p.protocol != RemoteProtocol::kSieve) return info;
  RemoteConnection model(p, "/v1/model");
  const std::string& shown = model.shown;
  RemoteStats stats;
  const std::string body = model.call("", stats);
  try {
    const json m = json::parse(body);
    const auto& a = m.at("architecture");
    if (!p.image_size) info.image_size = a.at("image_size").get<int>();
    if (m.contains("action")) {
      info.chunk = m["action"].value("chunk", 0);
      info.action_dim = m["action"].value("dim", 0);
    }
    info.model = m.value("name", "") + " " + m.value("version", "") + " (" + m.value("hash", "").substr(0, 19) + ")";
  } catch (const std::exception& e) {
    throw PolicyCallError(shown + " is not a Sieve model description: " + e.what());
  }
  if (info.image_size < 8 || info.image_size > 512)
    throw PolicyCallError(shown + " names an image size of " + std::to_string(info.image_size) + " (8..512 work)");
  return info;
}

RemoteController::RemoteController(const RemotePolicy& p, const RemoteInfo& info, RemoteStats& stats)
    : p_(p), info_(info), stats_(stats) {
  conn_ = std::make_unique<RemoteConnection>(p_, p_.protocol == RemoteProtocol::kSieve ? "/v1/act" : "/act");
}

RemoteController::~RemoteController() = default;

void RemoteController::set_episode(double keep_ratio, std::array<float, 2> pref, const std::string& pref_label,
                                   int exec_steps) {
  keep_ratio_ = keep_ratio;
  pref_ = pref;
  pref_label_ = pref_label;
  exec_steps_ = exec_steps;
}

void RemoteController::begin(sim::Env& env, const sim::EpisodeSpec&) {
  queue_.clear();
  instruction_ = env.instruction();
  kept_sum_ = 0;
  forwards_ = 0;
  last_kept_.clear();
}

std::string RemoteController::request_body(const sim::Observation& obs) const {
  const int S = info_.image_size;
  const std::string front(reinterpret_cast<const char*>(obs.front.data()), obs.front.size());
  const std::string wrist(reinterpret_cast<const char*>(obs.wrist.data()), obs.wrist.size());
  const std::vector<float> state(obs.state.begin(), obs.state.end());
  if (p_.protocol == RemoteProtocol::kSieve) {
    json j{{"instruction", instruction_},
           {"images", {{"front", {{"data", base64_encode(front)}, {"shape", {S, S, 3}}}},
                       {"wrist", {{"data", base64_encode(wrist)}, {"shape", {S, S, 3}}}}}},
           {"state", state},
           {"preference", {pref_[0], pref_[1]}},
           {"keep_ratio", keep_ratio_},
           {"deterministic", true}};
    return j.dump();
  }
  // OpenVLA: the preference as words in the instruction (what a language-conditioned policy
  // reads), and as weights and a keep ratio under keys OpenVLA ignores and Sieve's /act reads.
  std::string instruction = instruction_;
  const bool word = pref_label_.find_first_of("0123456789") == std::string::npos && pref_label_ != "balanced";
  if (word && !pref_label_.empty()) instruction += " " + pref_label_;
  json j{{"instruction", instruction}, {"preference", {pref_[0], pref_[1]}}, {"keep_ratio", keep_ratio_}};
  if (!p_.unnorm_key.empty()) j["unnorm_key"] = p_.unnorm_key;
  if (p_.openvla_oft) {
    j["full_image"] = numpy_array(front, "|u1", {S, S, 3});
    j["wrist_image"] = numpy_array(wrist, "|u1", {S, S, 3});
    std::string sb(state.size() * 4, '\0');
    std::memcpy(sb.data(), state.data(), sb.size());
    j["state"] = numpy_array(sb, "<f4", {static_cast<int>(state.size())});
    j["return_chunk"] = true;
  } else {
    j["image"] = numpy_array(front, "|u1", {S, S, 3});
  }
  return j.dump();
}

std::vector<std::vector<float>> RemoteController::parse_answer(const std::string& body) {
  try {
    json j = json::parse(body);
    if (p_.protocol == RemoteProtocol::kSieve) {
      auto rows = float_rows(j.at("actions"));
      if (j.contains("pruning")) {
        const auto& pr = j["pruning"];
        kept_sum_ += pr.value("k", 0);
        last_kept_ = pr.value("kept_indices", std::vector<int>{});
      }
      return rows;
    }
    if (j.is_string()) j = json::parse(j.get<std::string>());  // double-encoded json-numpy
    return float_rows(j);
  } catch (const std::exception& e) {
    throw PolicyCallError("the answer of " + conn_->shown + " is not an action (" + e.what() +
                          "): " + snippet(body));
  }
}

sim::Action RemoteController::act(sim::Env& env, const sim::Observation&) {
  if (queue_.empty()) {
    const sim::Observation& obs = env.observe_images();
    const auto rows = parse_answer(conn_->call(request_body(obs), stats_));
    const size_t n = std::min(rows.size(), static_cast<size_t>(exec_steps_));
    for (size_t h = 0; h < n; ++h) {
      std::array<float, 4> a;
      try {
        a = map_action(rows[h], p_.action_map);
      } catch (const std::invalid_argument& e) {
        throw PolicyCallError(e.what());
      }
      queue_.push_back(sim::Action{a[0], a[1], a[2], a[3]});
    }
    if (queue_.empty()) throw PolicyCallError("the answer of " + conn_->shown + " holds no action");
    ++forwards_;
  }
  sim::Action a = queue_.front();
  queue_.pop_front();
  return a;
}

}  // namespace sieve::eval
