// Act requests: parsing, validation, engine input, answer, overlay; see act.h.
#include "server/act.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <random>

#include "image/overlay.h"
#include "image/png.h"
#include "server/api_error.h"
#include "server/image_codec.h"

namespace sieve::server {
namespace {

using nlohmann::json;

const char* type_name(const json& j) { return j.type_name(); }

[[noreturn]] void bad(const std::string& msg) { throw api_error(400, msg); }

double get_number(const json& j, const std::string& field) {
  if (!j.is_number()) bad("'" + field + "' must be a number, got " + type_name(j));
  double v = j.get<double>();
  if (!std::isfinite(v)) bad("'" + field + "' must be finite");
  return v;
}

std::vector<double> get_numbers(const json& j, const std::string& field, size_t max_len = 64) {
  if (!j.is_array()) bad("'" + field + "' must be an array of numbers, got " + type_name(j));
  if (j.size() > max_len) bad("'" + field + "' has too many entries");
  std::vector<double> v;
  for (size_t i = 0; i < j.size(); ++i) v.push_back(get_number(j[i], field + "[" + std::to_string(i) + "]"));
  return v;
}

std::vector<double> parse_preference(const json& j) {
  if (j.is_array()) return get_numbers(j, "preference");
  if (j.is_object()) {
    std::vector<double> w;
    for (auto& name : lang::objective_names()) {
      if (!j.contains(name)) bad("'preference' object needs '" + name + "'");
      w.push_back(get_number(j.at(name), "preference." + name));
    }
    for (auto& [k, v] : j.items())
      if (std::find(lang::objective_names().begin(), lang::objective_names().end(), k) ==
          lang::objective_names().end())
        bad("'preference' has unknown objective '" + k + "'");
    return w;
  }
  bad("'preference' must be an array [efficiency, safety] or an object, got " +
      std::string(type_name(j)));
}

// A json-numpy array: returns (dtype, shape, raw bytes).
struct NumpyArray {
  std::string dtype;
  std::vector<int> shape;
  std::string bytes;
};

NumpyArray parse_numpy(const json& j, const std::string& field) {
  NumpyArray a;
  for (auto& [k, v] : j.items())
    if (k != "__numpy__" && k != "shape" && k != "dtype") bad("'" + field + "' has unknown field '" + k + "'");
  if (!j.at("__numpy__").is_string()) bad("'" + field + ".__numpy__' must be a base64 string");
  if (!j.contains("dtype") || !j["dtype"].is_string()) bad("'" + field + ".dtype' must be a string");
  if (!j.contains("shape") || !j["shape"].is_array()) bad("'" + field + ".shape' must be an array");
  a.dtype = j["dtype"].get<std::string>();
  for (auto& d : j["shape"]) {
    if (!d.is_number_integer() || d.get<int64_t>() < 0 || d.get<int64_t>() > (1 << 20))
      bad("'" + field + ".shape' must hold non-negative integers");
    a.shape.push_back(static_cast<int>(d.get<int64_t>()));
  }
  a.bytes = base64_decode(j["__numpy__"].get<std::string>(), field);
  return a;
}

// An image given as base64 PNG/JPEG, {"data", "shape", "dtype"} raw pixels, json-numpy,
// or (OpenVLA clients that forgot json-numpy) nested lists of shape (H, W, 3).
cv::Mat parse_image(const json& j, const std::string& field, const Limits& lim) {
  if (j.is_string()) return decode_image(base64_decode(j.get<std::string>(), field), lim.max_image_side, field);
  if (j.is_object()) {
    std::string data;
    std::vector<int> shape;
    std::string dtype = "uint8";
    if (j.contains("__numpy__")) {
      auto a = parse_numpy(j, field);
      data = std::move(a.bytes);
      shape = a.shape;
      dtype = a.dtype;
    } else {
      for (auto& [k, v] : j.items())
        if (k != "data" && k != "shape" && k != "dtype") bad("'" + field + "' has unknown field '" + k + "'");
      if (!j.contains("data") || !j["data"].is_string()) bad("'" + field + ".data' must be a base64 string");
      if (!j.contains("shape") || !j["shape"].is_array()) bad("'" + field + ".shape' must be [h, w, 3]");
      for (auto& d : j["shape"]) {
        if (!d.is_number_integer()) bad("'" + field + ".shape' must hold integers");
        int64_t v = d.get<int64_t>();
        if (v <= 0 || v > (1 << 20)) bad("'" + field + ".shape' entries must be positive");
        shape.push_back(static_cast<int>(v));
      }
      if (j.contains("dtype")) {
        if (!j["dtype"].is_string()) bad("'" + field + ".dtype' must be a string");
        dtype = j["dtype"].get<std::string>();
      }
      data = base64_decode(j["data"].get<std::string>(), field);
    }
    if (dtype != "uint8" && dtype != "|u1" && dtype != "u1")
      throw api_error(422, field + ": images must be uint8, got dtype '" + dtype + "'");
    if (shape.size() != 3) throw api_error(422, field + ": image shape must be [h, w, 3]");
    return raw_image(data, shape[0], shape[1], shape[2], lim.max_image_side, field);
  }
  if (j.is_array()) {
    const int h = static_cast<int>(j.size());
    if (h == 0 || !j[0].is_array()) bad("'" + field + "' as nested lists must be (H, W, 3)");
    const int w = static_cast<int>(j[0].size());
    if (w == 0) bad("'" + field + "' as nested lists must be (H, W, 3) with W >= 1");
    if (h > lim.max_image_side || w > lim.max_image_side)
      throw api_error(422, field + ": image larger than the limit of " +
                               std::to_string(lim.max_image_side) + " pixels a side");
    cv::Mat m(h, w, CV_8UC3);
    for (int y = 0; y < h; ++y) {
      if (!j[y].is_array() || static_cast<int>(j[y].size()) != w) bad("'" + field + "': ragged rows");
      for (int x = 0; x < w; ++x) {
        const json& px = j[y][x];
        if (!px.is_array() || px.size() != 3) bad("'" + field + "': pixels must be [r, g, b]");
        for (int c = 0; c < 3; ++c) {
          if (!px[c].is_number_integer() || px[c].get<int64_t>() < 0 || px[c].get<int64_t>() > 255)
            bad("'" + field + "': pixel values must be integers in 0..255");
          m.at<cv::Vec3b>(y, x)[c] = static_cast<uint8_t>(px[c].get<int>());
        }
      }
    }
    return m;
  }
  bad("'" + field + "' must be a base64 PNG/JPEG string or {data, shape, dtype}, got " +
      std::string(type_name(j)));
}

std::string get_string(const json& j, const std::string& field) {
  if (!j.is_string()) bad("'" + field + "' must be a string, got " + type_name(j));
  return j.get<std::string>();
}

void check_instruction(const std::string& s, const Limits& lim) {
  if (s.size() > lim.max_instruction)
    bad("'instruction' is " + std::to_string(s.size()) + " bytes; the limit is " +
        std::to_string(lim.max_instruction));
}

json parse_body(const std::string& body) {
  try {
    return json::parse(body);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for 1e999
    bad(std::string("malformed JSON: ") + e.what());
  }
}

double parse_text_number(const std::string& s, const std::string& field) {
  const char* b = s.c_str();
  char* e = nullptr;
  double v = std::strtod(b, &e);
  while (e && *e && std::isspace(static_cast<unsigned char>(*e))) ++e;
  if (e == b || (e && *e)) bad("'" + field + "' must be a number, got '" + s.substr(0, 40) + "'");
  if (!std::isfinite(v)) bad("'" + field + "' must be finite");
  return v;
}

std::vector<double> parse_text_numbers(const std::string& s, const std::string& field) {
  std::string t = s;
  // Accept "[a, b]" (JSON) or "a,b" / "a b".
  for (char& c : t)
    if (c == '[' || c == ']' || c == ',') c = ' ';
  std::vector<double> v;
  size_t i = 0;
  while (i < t.size()) {
    while (i < t.size() && std::isspace(static_cast<unsigned char>(t[i]))) ++i;
    if (i >= t.size()) break;
    size_t j = i;
    while (j < t.size() && !std::isspace(static_cast<unsigned char>(t[j]))) ++j;
    v.push_back(parse_text_number(t.substr(i, j - i), field));
    if (v.size() > 64) bad("'" + field + "' has too many entries");
    i = j;
  }
  return v;
}

bool parse_text_bool(const std::string& s, const std::string& field) {
  if (s == "true" || s == "1" || s == "yes" || s == "on") return true;
  if (s == "false" || s == "0" || s == "no" || s == "off") return false;
  bad("'" + field + "' must be true or false");
}

void set_keep_ratio(ActRequest& r, double v) {
  if (!(v > 0 && v <= 1)) bad("'keep_ratio' must be in (0, 1]");
  r.keep_ratio = v;
}
void set_keep_tokens(ActRequest& r, double v) {
  if (v != std::floor(v) || v < 1 || v > 1e6) bad("'keep_tokens' must be a positive integer");
  r.keep_tokens = static_cast<int>(v);
}
void set_budget(ActRequest& r, double v) {
  if (!(v > 0) || v > 1e6) bad("'latency_budget_ms' must be a positive number of milliseconds");
  r.latency_budget_ms = v;
}
void set_request_id(ActRequest& r, const std::string& s) {
  if (s.size() > 128) bad("'request_id' is longer than 128 bytes");
  for (unsigned char c : s)
    if (c < 0x20 || c == 0x7F) bad("'request_id' must not contain control characters");
  r.request_id = s;
}

}  // namespace

std::vector<std::string> camera_names(const policy::PolicyConfig& cfg) {
  if (cfg.num_views == 2) return {"front", "wrist"};
  if (cfg.num_views == 1) return {"front"};
  std::vector<std::string> v;
  for (int i = 0; i < cfg.num_views; ++i) v.push_back("view" + std::to_string(i));
  return v;
}

ActRequest parse_act_json(const std::string& body, const Limits& lim) {
  json j = parse_body(body);
  if (!j.is_object()) bad("the body must be a JSON object, got " + std::string(type_name(j)));
  ActRequest r;
  static const std::vector<std::string> known = {
      "instruction", "images", "state", "preference", "keep_ratio", "keep_tokens",
      "latency_budget_ms", "seed", "deterministic", "request_id", "resize"};
  for (auto& [k, v] : j.items())
    if (std::find(known.begin(), known.end(), k) == known.end()) bad("unknown field '" + k + "'");
  if (!j.contains("instruction")) bad("'instruction' is required");
  r.instruction = get_string(j["instruction"], "instruction");
  check_instruction(r.instruction, lim);
  if (!j.contains("images")) bad("'images' is required: an object camera -> image");
  const json& im = j["images"];
  if (!im.is_object()) bad("'images' must be an object camera -> image, got " + std::string(type_name(im)));
  if (im.size() > 16) bad("'images' has too many cameras");
  for (auto& [cam, v] : im.items()) r.images[cam] = parse_image(v, "images." + cam, lim);
  if (j.contains("state")) r.state = get_numbers(j["state"], "state");
  if (j.contains("preference") && !j["preference"].is_null()) r.preference = parse_preference(j["preference"]);
  if (j.contains("keep_ratio")) set_keep_ratio(r, get_number(j["keep_ratio"], "keep_ratio"));
  if (j.contains("keep_tokens")) {
    if (!j["keep_tokens"].is_number_integer()) bad("'keep_tokens' must be an integer");
    set_keep_tokens(r, get_number(j["keep_tokens"], "keep_tokens"));
  }
  if (j.contains("latency_budget_ms")) set_budget(r, get_number(j["latency_budget_ms"], "latency_budget_ms"));
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned()) bad("'seed' must be a non-negative integer");
    r.seed = j["seed"].get<uint64_t>();
  }
  if (j.contains("deterministic")) {
    if (!j["deterministic"].is_boolean()) bad("'deterministic' must be a boolean");
    r.deterministic = j["deterministic"].get<bool>();
  }
  if (j.contains("resize")) {
    if (!j["resize"].is_boolean()) bad("'resize' must be a boolean");
    r.resize = j["resize"].get<bool>();
  }
  if (j.contains("request_id")) set_request_id(r, get_string(j["request_id"], "request_id"));
  return r;
}

ActRequest parse_act_multipart(const std::vector<FormPart>& parts, const Limits& lim) {
  ActRequest r;
  bool have_instruction = false;
  for (auto& p : parts) {
    const std::string& n = p.name;
    if (!p.filename.empty() || n == "front" || n == "wrist" || n.rfind("view", 0) == 0 ||
        n.rfind("images.", 0) == 0) {
      std::string cam = n.rfind("images.", 0) == 0 ? n.substr(7) : n;
      if (cam.empty()) bad("an image part needs a camera name");
      if (r.images.count(cam)) bad("camera '" + cam + "' given twice");
      r.images[cam] = decode_image(p.content, lim.max_image_side, cam);
    } else if (n == "instruction") {
      r.instruction = p.content;
      check_instruction(r.instruction, lim);
      have_instruction = true;
    } else if (n == "state") {
      r.state = parse_text_numbers(p.content, "state");
    } else if (n == "preference") {
      r.preference = parse_text_numbers(p.content, "preference");
    } else if (n == "keep_ratio") {
      set_keep_ratio(r, parse_text_number(p.content, n));
    } else if (n == "keep_tokens") {
      set_keep_tokens(r, parse_text_number(p.content, n));
    } else if (n == "latency_budget_ms") {
      set_budget(r, parse_text_number(p.content, n));
    } else if (n == "seed") {
      double v = parse_text_number(p.content, n);
      if (v < 0 || v != std::floor(v) || v > 9.007199254740992e15) bad("'seed' must be a non-negative integer");
      r.seed = static_cast<uint64_t>(v);
    } else if (n == "deterministic") {
      r.deterministic = parse_text_bool(p.content, n);
    } else if (n == "resize") {
      r.resize = parse_text_bool(p.content, n);
    } else if (n == "request_id") {
      set_request_id(r, p.content);
    } else {
      bad("unknown form field '" + n + "'");
    }
  }
  if (!have_instruction) bad("'instruction' is required");
  return r;
}

ActRequest parse_act_openvla(const std::string& body, const Limits& lim, bool* double_encoded,
                             bool* return_chunk) {
  json j = parse_body(body);
  *double_encoded = false;
  *return_chunk = false;
  if (j.is_object() && j.contains("encoded")) {
    if (j.size() != 1) bad("a double-encoded body must have 'encoded' as its only key");
    if (!j["encoded"].is_string()) bad("'encoded' must be a JSON string");
    j = parse_body(j["encoded"].get<std::string>());
    *double_encoded = true;
  }
  if (!j.is_object()) bad("the body must be a JSON object");
  ActRequest r;
  r.resize = true;
  for (auto& [k, v] : j.items()) {
    if (k == "image" || k == "full_image") {
      r.images["front"] = parse_image(v, k, lim);
    } else if (k.find("wrist") != std::string::npos) {
      if (r.images.count("wrist")) bad("more than one wrist image");
      r.images["wrist"] = parse_image(v, k, lim);
    } else if (k == "instruction") {
      r.instruction = get_string(v, k);
      check_instruction(r.instruction, lim);
    } else if (k == "state" || k == "proprio") {
      if (v.is_object() && v.contains("__numpy__")) {
        auto a = parse_numpy(v, k);
        std::vector<double> s;
        if (a.dtype == "<f4" || a.dtype == "float32") {
          if (a.bytes.size() % 4) bad("'" + k + "': bytes do not match dtype");
          for (size_t i = 0; i < a.bytes.size(); i += 4) {
            float f;
            std::memcpy(&f, a.bytes.data() + i, 4);
            s.push_back(f);
          }
        } else if (a.dtype == "<f8" || a.dtype == "float64") {
          if (a.bytes.size() % 8) bad("'" + k + "': bytes do not match dtype");
          for (size_t i = 0; i < a.bytes.size(); i += 8) {
            double d;
            std::memcpy(&d, a.bytes.data() + i, 8);
            s.push_back(d);
          }
        } else {
          bad("'" + k + "': dtype must be <f4 or <f8");
        }
        for (double d : s)
          if (!std::isfinite(d)) bad("'" + k + "' must be finite");
        r.state = s;
      } else {
        r.state = get_numbers(v, k);
      }
    } else if (k == "unnorm_key") {
      if (!v.is_string() && !v.is_null()) bad("'unnorm_key' must be a string");
    } else if (k == "return_chunk") {
      if (!v.is_boolean()) bad("'return_chunk' must be a boolean");
      *return_chunk = v.get<bool>();
    } else if (k == "preference") {
      r.preference = parse_preference(v);
    } else if (k == "keep_ratio") {
      set_keep_ratio(r, get_number(v, k));
    } else {
      bad("unknown field '" + k + "'");
    }
  }
  if (!j.contains("instruction")) bad("'instruction' is required");
  if (r.images.empty()) bad("'image' is required");
  return r;
}

json numpy_json(const std::vector<float>& data, const std::vector<int>& shape) {
  std::string bytes(data.size() * 4, '\0');
  std::memcpy(bytes.data(), data.data(), bytes.size());  // little-endian host
  return json{{"__numpy__", base64_encode(bytes)}, {"dtype", "<f4"}, {"shape", shape}};
}

InferInput make_input(const ActRequest& r, const Engine& engine, const lang::PreferenceParser& parser,
                      double default_keep, Resolved* res) {
  const auto& cfg = engine.model().policy.config();
  const auto cams = camera_names(cfg);
  const int S = cfg.image_size;
  InferInput in;
  // Instruction and preference.
  if (r.instruction.find_first_not_of(" \t\r\n") == std::string::npos)
    bad("'instruction' must not be empty");
  try {
    res->command = parser.parse(r.instruction, r.preference);
  } catch (const lang::ParseError& e) {
    bad(e.what());
  }
  if (res->command.instruction.empty())
    bad("'instruction' has no task words once the preference words are removed");
  in.tokens = engine.model().tokenizer.encode(res->command.instruction, cfg.max_instr_len);
  int unknown = 0;
  for (auto t : in.tokens) unknown += t == policy::Tokenizer::kUnk;
  if (unknown) res->warnings.push_back(std::to_string(unknown) + " instruction word(s) are not in the model's vocabulary");
  if (static_cast<int>(res->command.weights.size()) != cfg.pref_dim)
    throw api_error(422, "the model has " + std::to_string(cfg.pref_dim) + " objectives");
  for (double w : res->command.weights) in.pref.push_back(static_cast<float>(w));
  // Images: every camera known and of the model's size (or resized on request).
  if (r.images.empty()) bad("'images' must hold at least one camera");
  in.images.assign(static_cast<size_t>(cfg.num_views) * S * S * 3, 0);
  for (auto& [cam, m] : r.images) {
    auto it = std::find(cams.begin(), cams.end(), cam);
    if (it == cams.end()) {
      std::string list;
      for (auto& c : cams) list += (list.empty() ? "" : ", ") + c;
      throw api_error(422, "unknown camera '" + cam + "'; this model has: " + list);
    }
    cv::Mat img = m;
    if (img.rows != S || img.cols != S) {
      if (!r.resize)
        throw api_error(422, "images." + cam + " is " + std::to_string(img.cols) + "x" +
                                 std::to_string(img.rows) + "; the model takes " +
                                 std::to_string(S) + "x" + std::to_string(S) +
                                 " (send \"resize\": true to resize on the server)");
      cv::resize(m, img, cv::Size(S, S), 0, 0, cv::INTER_AREA);
    }
    if (!img.isContinuous()) img = img.clone();
    size_t v = static_cast<size_t>(it - cams.begin());
    std::memcpy(in.images.data() + v * S * S * 3, img.data, static_cast<size_t>(S) * S * 3);
  }
  for (auto& c : cams)
    if (!r.images.count(c)) res->warnings.push_back("camera '" + c + "' missing: filled with zeros");
  // State.
  if (r.state) {
    if (static_cast<int>(r.state->size()) != cfg.state_dim)
      throw api_error(422, "'state' must have " + std::to_string(cfg.state_dim) + " entries, got " +
                               std::to_string(r.state->size()));
    for (double s : *r.state) {
      // finite as a double but beyond float range would reach the network as infinity
      if (!(std::fabs(s) <= std::numeric_limits<float>::max())) {
        char v[32];
        std::snprintf(v, sizeof v, "%g", s);
        bad(std::string("'state' entries must be finite floats, got ") + v);
      }
      in.state.push_back(static_cast<float>(s));
    }
  } else {
    in.state.assign(cfg.state_dim, 0.f);
    res->warnings.push_back("no 'state': zeros used");
  }
  // Pruning budget.
  const int N = cfg.num_visual();
  res->total_tokens = N;
  if (r.keep_ratio && r.keep_tokens) bad("give 'keep_ratio' or 'keep_tokens', not both");
  int k_req;
  if (r.keep_tokens) {
    if (*r.keep_tokens > N) bad("'keep_tokens' must be at most " + std::to_string(N));
    k_req = *r.keep_tokens;
    res->budget_source = "keep_tokens";
  } else {
    policy::PruneConfig pc;
    pc.keep_ratio = r.keep_ratio ? *r.keep_ratio : default_keep;
    k_req = pc.resolve_k(N);
    res->budget_source = r.keep_ratio ? "keep_ratio" : "default";
  }
  if (r.latency_budget_ms) {
    bool met = true;
    int kb = engine.choose_k(*r.latency_budget_ms, N, &met);
    if ((!r.keep_ratio && !r.keep_tokens) || kb < k_req) {
      k_req = kb;
      res->budget_source = "latency_budget";
    }
    res->budget_met = met;
    if (!met) res->warnings.push_back("latency_budget_ms is below the fastest measured forward; k = 1");
  }
  in.prune.k = k_req;
  res->k = k_req;
  // Seed: given, or drawn (and reported so the request can be replayed).
  if (r.seed) {
    res->seed = *r.seed;
  } else {
    static std::atomic<uint64_t> counter{std::random_device{}()};
    res->seed = (counter.fetch_add(0x9E3779B97F4A7C15ull) >> 11);
  }
  in.seed = res->seed;
  in.prune.seed = res->seed;
  in.prune.noise = false;
  in.deterministic = r.deterministic;
  return in;
}

namespace {

// The act answer is written straight into one string: building an nlohmann tree of the
// kept indices, scores and mask grids and then dumping it cost about as much as decoding a
// camera image (measured ~0.1 ms per request). Numbers use the shortest round-trip form;
// strings go through nlohmann's escaping; non-finite numbers become null, as nlohmann does.
struct Writer {
  std::string s;
  char buf[32];
  void raw(const char* t) { s += t; }
  void key(const char* k) {  // ,"k":  (the caller opens the object)
    if (s.back() != '{') s += ',';
    s += '"';
    s += k;
    s += "\":";
  }
  void str(const std::string& v) { s += json(v).dump(-1, ' ', false, json::error_handler_t::replace); }
  template <typename F>
  void num(F v) {
    if (!std::isfinite(v)) {
      s += "null";
      return;
    }
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    s.append(buf, r.ptr);
  }
  void integer(long long v) {
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    s.append(buf, r.ptr);
  }
  void uinteger(unsigned long long v) {
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    s.append(buf, r.ptr);
  }
  void boolean(bool v) { s += v ? "true" : "false"; }
  template <typename It, typename Fn>
  void array(It b, It e, Fn each) {
    s += '[';
    for (It i = b; i != e; ++i) {
      if (i != b) s += ',';
      each(*i);
    }
    s += ']';
  }
  template <typename V>
  void numbers(const V& v) {
    array(v.begin(), v.end(), [&](auto x) { num(x); });
  }
  void ints(const std::vector<int>& v) {
    array(v.begin(), v.end(), [&](int x) { integer(x); });
  }
  void strings(const std::vector<std::string>& v) {
    array(v.begin(), v.end(), [&](const std::string& x) { str(x); });
  }
};

}  // namespace

std::string act_response(const ActRequest& r, const Resolved& res, const InferOutput& out,
                         const Engine& engine, const Timing& t) {
  const auto& cfg = engine.model().policy.config();
  const auto& model = engine.model();
  const int H = cfg.chunk, A = cfg.action_dim;
  const auto& objectives = lang::objective_names();
  Writer w;
  w.s.reserve(4096);
  w.raw("{");
  w.key("request_id"), w.str(r.request_id);
  w.key("model"), w.raw("{");
  w.key("name"), w.str(model.name);
  w.key("version"), w.str(model.version);
  w.key("hash"), w.str(model.hash);
  w.raw("}");
  w.key("actions"), w.raw("[");
  for (int h = 0; h < H; ++h) {
    if (h) w.raw(",");
    w.array(out.actions.begin() + h * A, out.actions.begin() + (h + 1) * A, [&](float x) { w.num(x); });
  }
  w.raw("]");
  w.key("chunk"), w.integer(H);
  w.key("action_dim"), w.integer(A);
  w.key("deterministic"), w.boolean(r.deterministic);
  w.key("log_prob");
  if (out.log_prob) w.num(*out.log_prob); else w.raw("null");
  w.key("instruction"), w.raw("{");
  w.key("input"), w.str(r.instruction);
  w.key("task"), w.str(res.command.instruction);
  w.raw("}");
  w.key("preference"), w.raw("{");
  w.key("weights"), w.numbers(res.command.weights);
  w.key("objectives"), w.strings(objectives);
  w.key("by_objective"), w.raw("{");
  for (size_t i = 0; i < objectives.size() && i < res.command.weights.size(); ++i)
    w.key(objectives[i].c_str()), w.num(res.command.weights[i]);
  w.raw("}");
  w.key("source"), w.str(lang::source_name(res.command.source));
  w.key("matched");
  w.array(res.command.matches.begin(), res.command.matches.end(), [&](const lang::Match& m) {
    w.raw("{");
    w.key("text"), w.str(m.text);
    w.key("word"), w.str(m.word);
    w.key("canonical"), w.str(m.canonical);
    w.key("modifiers"), w.strings(m.modifiers);
    w.key("edit_distance"), w.integer(m.edit_distance);
    w.key("efficiency"), w.num(m.efficiency);
    w.key("span"), w.raw("["), w.integer(static_cast<long long>(m.begin)), w.raw(","),
        w.integer(static_cast<long long>(m.end)), w.raw("]");
    w.raw("}");
  });
  w.raw("}");
  // Pruning; per camera the local kept indices and the patch mask grid (rows top first).
  w.key("pruning"), w.raw("{");
  w.key("k"), w.integer(out.k);
  w.key("total_tokens"), w.integer(res.total_tokens);
  w.key("keep_ratio"), w.num(res.total_tokens ? double(out.k) / res.total_tokens : 0.0);
  w.key("budget_source"), w.str(res.budget_source);
  w.key("budget_met"), w.boolean(res.budget_met);
  w.key("kept_indices"), w.ints(out.kept);
  w.key("scores"), w.numbers(out.scores);
  const auto cams = camera_names(cfg);
  const int P = cfg.patches_per_view(), side = cfg.patches_per_side();
  w.key("cameras"), w.raw("{");
  std::vector<int> local;
  std::vector<char> mask(static_cast<size_t>(P));
  for (size_t v = 0; v < cams.size(); ++v) {
    local.clear();
    std::fill(mask.begin(), mask.end(), 0);
    for (int idx : out.kept)
      if (idx / P == static_cast<int>(v)) {
        local.push_back(idx % P);
        mask[idx % P] = 1;
      }
    w.key(cams[v].c_str()), w.raw("{");
    w.key("kept"), w.ints(local);
    w.key("kept_count"), w.integer(static_cast<long long>(local.size()));
    w.key("mask"), w.raw("[");
    for (int y = 0; y < side; ++y) {
      w.raw(y ? ",[" : "[");
      for (int x = 0; x < side; ++x) {
        if (x) w.s += ',';
        w.s += mask[y * side + x] ? '1' : '0';
      }
      w.raw("]");
    }
    w.raw("]}");
  }
  w.raw("}");
  w.key("patch_size"), w.integer(cfg.patch_size);
  w.key("grid"), w.raw("["), w.integer(side), w.raw(","), w.integer(side), w.raw("]");
  w.key("ranking"), w.str("learned");
  w.key("noise"), w.raw("{");
  w.key("enabled"), w.boolean(false);
  w.key("seed"), w.uinteger(res.seed);
  w.raw("}}");
  w.key("seed"), w.uinteger(res.seed);
  w.key("timing_ms"), w.raw("{");
  w.key("queue"), w.num(out.queue_ms);
  w.key("decode"), w.num(t.decode_ms);
  w.key("forward"), w.num(out.forward_ms);
  w.key("total"), w.num(t.total_ms);
  w.key("batch_size"), w.integer(out.batch_size);
  w.raw("}");
  w.key("warnings"), w.strings(res.warnings);
  w.raw("}");
  return std::move(w.s);
}

std::string overlay_png(const InferInput& in, const InferOutput& out, const policy::PolicyConfig& cfg,
                        int scale) {
  const int S = cfg.image_size;
  std::vector<const uint8_t*> views;
  for (int v = 0; v < cfg.num_views; ++v) views.push_back(in.images.data() + static_cast<size_t>(v) * S * S * 3);
  return image::encode_png(image::kept_patch_canvas(views, S, scale, cfg.patches_per_side(), &out.kept));
}

}  // namespace sieve::server
