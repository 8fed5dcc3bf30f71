// A policy behind someone else's HTTP server, driven by the evaluation grid: every decision
// sends the cameras' frames, the state and the instruction (with the preference) to the
// server and executes the action chunk it answers, as a local policy's would be. Two wire
// formats: Sieve's own `POST /v1/act` and OpenVLA's `POST /act` (json-numpy; the OpenVLA-OFT
// keys on request). Each call has a timeout and bounded retries with back-off; a call that
// still fails ends its episode as a policy error, which the grid counts apart from the task's
// failures (eval.h).
#pragma once
#include <array>
#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "sim/runner.h"

namespace sieve::eval {

enum class RemoteProtocol { kSieve, kOpenVla };

// How the remote's action vector maps onto Sieve's (dx, dy, dz, grip), grip +1 open, -1 closed.
//   sieve         4-D (dx, dy, dz, grip) as Sieve's own policies answer
//   xyz-rpy-grip  7-D (dx, dy, dz, roll, pitch, yaw, grip), grip in [-1, 1] with +1 open;
//                 the rotation is dropped (Sieve's robot has no wrist rotation)
//   xyz-rpy-grip01  as xyz-rpy-grip with grip in [0, 1], 1 open (OpenVLA's Bridge convention),
//                 mapped to 2 * grip - 1
//   xyz-rpy-closegrip  as xyz-rpy-grip with the sign flipped, +1 closed (LIBERO's convention)
//   auto          sieve for 4-D answers, xyz-rpy-grip01 for 7-D ones
enum class ActionMap { kAuto, kSieve, kXyzRpyGrip, kXyzRpyGrip01, kXyzRpyCloseGrip };
ActionMap parse_action_map(const std::string& name);  // std::invalid_argument naming the choices
std::string action_map_name(ActionMap m);
// Maps one remote action; std::invalid_argument when its length does not fit the map.
std::array<float, 4> map_action(const std::vector<float>& a, ActionMap m);

struct RemotePolicy {
  std::string url;  // http(s)://host[:port][/prefix][?query]; the route is appended to the path
  RemoteProtocol protocol = RemoteProtocol::kSieve;
  std::vector<std::pair<std::string, std::string>> headers;  // sent with every call, never shown
  int timeout_ms = 10000;  // connect, send and receive, per try
  int retries = 2;         // tries after the first, on connection errors, timeouts, 429 and 5xx
  int backoff_ms = 100;    // wait before the first retry, doubled before each further one
  ActionMap action_map = ActionMap::kAuto;
  int image_size = 0;      // frames' side; 0: the remote's /v1/model (Sieve) or 64
  bool openvla_oft = false;  // OpenVLA-OFT keys: full_image, wrist_image, state, return_chunk
  std::string unnorm_key;    // OpenVLA's dataset statistics key, sent when set
  int max_consecutive_errors = 5;  // episodes in a row with a policy error before the run stops
  // std::invalid_argument with a message a user can act on.
  void validate() const;
};

// The parts of a policy URL. Throws std::invalid_argument unless http or https with a host.
struct PolicyUrl {
  std::string scheme, host, path, query;  // path without a trailing '/', query without '?'
  int port = 0;
  std::string origin() const;  // scheme://host:port
};
PolicyUrl parse_policy_url(const std::string& url);
// The URL without its query string and user info (what is shown and stored).
std::string public_url(const std::string& url);
// "K: V" -> {K, V}; std::invalid_argument for a malformed header or a forbidden name (Host,
// Content-Length, Content-Type, Transfer-Encoding, Connection).
std::pair<std::string, std::string> parse_header_line(const std::string& line);

// What a job or a report says about the remote: URL without its query, protocol, header
// names only, and the call settings. Never a credential.
nlohmann::json describe_remote(const RemotePolicy& p);

// A call that failed after its retries, or an answer that cannot be an action.
class PolicyCallError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Counters of a remote run, shared by its controllers.
struct RemoteStats {
  std::atomic<long> calls{0}, retries{0}, failures{0};
  std::atomic<long long> call_us{0};  // wall time inside successful calls
};

// One route of a policy server (remote_policy.cc).
struct RemoteConnection;

// What the remote said about itself (Sieve protocol: GET /v1/model), or defaults.
struct RemoteInfo {
  int image_size = 64, chunk = 0, action_dim = 0;  // 0: unknown
  std::string model;                                // "name version (hash)" when known
};
// Asks a Sieve server for its model (one call, the policy's timeout); defaults for OpenVLA.
// Throws PolicyCallError when a Sieve server does not answer or answers no model.
RemoteInfo probe_remote(const RemotePolicy& p);

// The remote policy as a simulator controller (one per worker thread). act() throws
// PolicyCallError when a decision's call fails after its retries.
class RemoteController : public sim::Controller {
 public:
  RemoteController(const RemotePolicy& p, const RemoteInfo& info, RemoteStats& stats);
  ~RemoteController() override;
  void set_episode(double keep_ratio, std::array<float, 2> pref, const std::string& pref_label, int exec_steps);
  void begin(sim::Env& env, const sim::EpisodeSpec& spec) override;
  sim::Action act(sim::Env& env, const sim::Observation& obs) override;
  double mean_kept() const { return forwards_ ? kept_sum_ / forwards_ : 0.0; }
  const std::vector<int>& last_kept() const { return last_kept_; }

 private:
  std::string request_body(const sim::Observation& obs) const;
  std::vector<std::vector<float>> parse_answer(const std::string& body);

  std::unique_ptr<RemoteConnection> conn_;  // POST /v1/act or /act
  RemotePolicy p_;
  RemoteInfo info_;
  RemoteStats& stats_;
  std::string instruction_, pref_label_;
  double keep_ratio_ = 1.0;
  std::array<float, 2> pref_{0.5f, 0.5f};
  int exec_steps_ = 2;
  std::deque<sim::Action> queue_;
  std::vector<int> last_kept_;
  double kept_sum_ = 0;
  int forwards_ = 0;
};

}  // namespace sieve::eval
