// The act request: parsed from JSON, multipart/form-data or OpenVLA's json-numpy wire format
// into one plain struct, validated against the model, turned into an engine input, and the
// engine's output turned into the JSON answer. Parse and type errors throw ApiError 400,
// semantically wrong input (image size, unknown camera) 422. Pure functions: thread-safe.
#pragma once
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "lang/preference_parser.h"
#include "server/engine.h"

namespace sieve::server {

struct Limits {
  int max_image_side = 1024;      // pixels, checked on the header before decoding
  size_t max_instruction = 1024;  // bytes
};

struct ActRequest {
  std::string instruction;
  std::map<std::string, cv::Mat> images;  // camera -> RGB 8-bit
  std::optional<std::vector<double>> state;
  std::optional<std::vector<double>> preference;  // overrides words
  std::optional<double> keep_ratio;
  std::optional<int> keep_tokens;
  std::optional<double> latency_budget_ms;
  std::optional<uint64_t> seed;
  bool deterministic = true;
  bool resize = false;  // resize images to the model's size instead of answering 422
  std::string request_id;
};

// Camera names of a model: {"front", "wrist"} for two views, {"front"} for one, else view<i>.
std::vector<std::string> camera_names(const policy::PolicyConfig& cfg);

// POST /v1/act and /v1/act/overlay bodies.
ActRequest parse_act_json(const std::string& body, const Limits& lim);
// multipart/form-data: parts named like the JSON fields; images as files named by camera.
struct FormPart {
  std::string name, filename, content_type, content;
};
ActRequest parse_act_multipart(const std::vector<FormPart>& parts, const Limits& lim);

// OpenVLA / OpenVLA-OFT `POST /act`: {"image"|"full_image"|"*wrist*": json-numpy uint8 array
// (or nested lists), "instruction", "unnorm_key"?, "state"?}, or {"encoded": "<that as a JSON
// string>"}. Images are resized to the model's size. *double_encoded tells how to answer;
// *return_chunk asks for the whole chunk (OFT) instead of the first action (OpenVLA).
ActRequest parse_act_openvla(const std::string& body, const Limits& lim, bool* double_encoded,
                             bool* return_chunk);
// A json-numpy array {"__numpy__": base64, "dtype": "<f4", "shape": [...]}.
nlohmann::json numpy_json(const std::vector<float>& data, const std::vector<int>& shape);

// What the parser and the pruning budget resolved to, for the answer.
struct Resolved {
  lang::ParsedCommand command;
  int k = 0, total_tokens = 0;
  std::string budget_source;  // "keep_ratio" | "keep_tokens" | "latency_budget" | "default"
  bool budget_met = true;
  uint64_t seed = 0;
  std::vector<std::string> warnings;
};

// Validates `r` against the model (cameras, sizes, state, instruction) and builds the engine
// input. default_keep: the keep ratio when the request names none.
InferInput make_input(const ActRequest& r, const Engine& engine, const lang::PreferenceParser& parser,
                      double default_keep, Resolved* res);

struct Timing {
  double decode_ms = 0, total_ms = 0;
};
// The JSON answer of /v1/act, as text (written directly, without a JSON tree).
std::string act_response(const ActRequest& r, const Resolved& res, const InferOutput& out,
                         const Engine& engine, const Timing& t);

// PNG of the camera views side by side, upscaled, with the kept patches outlined and the
// others dimmed (PARL-VLA Fig. 4).
std::string overlay_png(const InferInput& in, const InferOutput& out, const policy::PolicyConfig& cfg,
                        int scale = 4);

}  // namespace sieve::server
