// In-process HTTP tests: a Server on a free port with an untrained policy loaded from a
// checkpoint the test writes through the policy API, driven by a real httplib client.
// Covers every route, the error shape and status of at least 50 hostile requests (the
// server must stay healthy after each), API keys, CORS, readiness before the model, and
// dynamic batching observed through /metrics.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <fstream>
#include <optional>
#include <thread>

#include <cerrno>
#include <chrono>
#include <cstring>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include "image/png.h"
#include "policy/checkpoint.h"
#include "server/image_codec.h"
#include "server/server.h"

// After Eigen: httplib's system headers define macros that break Eigen's templates.
#include <httplib.h>

using namespace sieve::server;
using nlohmann::json;

namespace {

std::string png_bytes(int w, int h, int seed = 0) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 4 + seed), uchar(y * 4), uchar(seed * 3));
  return sieve::image::encode_png(m);
}

std::string fake_png_header(uint32_t w, uint32_t h) {
  std::string s("\x89PNG\r\n\x1a\n", 8);
  s += std::string("\0\0\0\x0dIHDR", 8);
  for (uint32_t v : {w, h})
    for (int i = 3; i >= 0; --i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
  s += std::string("\x08\x02\0\0\0garbagegarbage", 19);
  return s;
}

// A running server; `keys` non-empty requires a key.
struct Running {
  static EngineOptions default_engine() {
    EngineOptions eo;
    eo.max_batch = 8;
    return eo;
  }
  std::unique_ptr<Server> server;
  std::shared_ptr<Engine> engine;
  std::thread thread;
  int port = 0;
  Running(std::vector<std::string> keys, bool attach_model, size_t max_body = 1u << 20,
          EngineOptions eo = default_engine()) {
    ServerOptions o;
    o.port = 0;
    o.api_keys = std::move(keys);
    o.cors_origins = {"http://allowed.example"};
    o.max_body_bytes = max_body;
    o.http_threads = 16;
    o.dashboard_dir = std::string(SIEVE_SOURCE_DIR) + "/dashboard";
    o.openapi_path = std::string(SIEVE_SOURCE_DIR) + "/api/openapi.yaml";
    server = std::make_unique<Server>(o);
    std::string err;
    if (!server->bind(&err)) throw std::runtime_error(err);
    port = server->port();
    thread = std::thread([this] { server->run(); });
    if (attach_model) {
      // Write an untrained checkpoint through the policy API and load it like `serve --model`.
      auto m0 = random_model(sieve::policy::PolicyConfig{}, 5,
                             {"open the drawer", "press the button", "close the window"});
      std::string path = testing::TempDir() + "/sieve_http_test.ckpt";
      sieve::policy::save_checkpoint(path, m0.policy, m0.tokenizer, m0.metadata);
      // Its manifest beside it, as models/default.json is beside the shipped policy.
      std::ofstream(testing::TempDir() + "/sieve_http_test.json")
          << R"({"stage": "bc", "evaluation": {"episodes": 14, "successes": 7, "success_rate": 0.5}})";
      engine = std::make_shared<Engine>(load_model(path), eo, &server->metrics());
      engine->start();
      server->attach(engine);
    }
  }
  ~Running() {
    server->drain();
    server->stop();
    thread.join();
    if (engine) engine->stop();
  }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(20, 0);
    return c;
  }
};

class Http : public testing::Test {
 protected:
  static void SetUpTestSuite() { srv_ = new Running({}, true); }
  static void TearDownTestSuite() {
    delete srv_;
    srv_ = nullptr;
  }
  static Running* srv_;
  static json act_body(const std::string& instruction = "open the drawer carefully") {
    return {{"instruction", instruction},
            {"images", {{"front", base64_encode(png_bytes(64, 64, 1))}, {"wrist", base64_encode(png_bytes(64, 64, 2))}}},
            {"state", {0.0, 0.5, 0.2, 1.0}}};
  }
};
Running* Http::srv_ = nullptr;

void expect_error_shape(const httplib::Result& r, int status, const std::string& what) {
  ASSERT_TRUE(r) << what << ": no response";
  EXPECT_EQ(r->status, status) << what << ": " << r->body.substr(0, 300);
  auto j = json::parse(r->body, nullptr, false);
  ASSERT_TRUE(j.is_object()) << what << ": body is not JSON: " << r->body.substr(0, 200);
  ASSERT_TRUE(j.contains("error")) << what;
  EXPECT_EQ(j["error"]["code"], status) << what;
  EXPECT_TRUE(j["error"]["type"].is_string()) << what;
  EXPECT_TRUE(j["error"]["message"].is_string()) << what;
  EXPECT_NE(r->get_header_value("Content-Type").find("application/json"), std::string::npos) << what;
}

// Debian's libcpp-httplib listens with a backlog of 5; `sieve serve` deepens it, so that 64
// clients connecting at once are all taken in by the kernel. Bound but not accepting: with a
// backlog of 5 only about 6 handshakes complete and the rest wait for a SYN retransmit (1 s).
// Sends `request` on a fresh connection and returns everything the server writes until it
// closes the connection (at most 5 s).
std::string raw_exchange(int port, const std::string& request) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) return "connect failed";
  timeval tv{5, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string out;
  char buf[4096];
  for (ssize_t n; (n = ::recv(fd, buf, sizeof buf, 0)) > 0;) out.append(buf, static_cast<size_t>(n));
  ::close(fd);
  return out;
}

TEST(HttpListen, ASecondServerCannotTakeTheSamePort) {
  ServerOptions o;
  o.port = 0;
  o.dashboard_dir = std::string(SIEVE_SOURCE_DIR) + "/dashboard";
  o.openapi_path = std::string(SIEVE_SOURCE_DIR) + "/api/openapi.yaml";
  Server first(o);
  std::string err;
  ASSERT_TRUE(first.bind(&err)) << err;
  o.port = first.port();
  Server second(o);  // with SO_REUSEPORT the kernel would split clients between the two
  EXPECT_FALSE(second.bind(&err));
  EXPECT_NE(err.find("cannot bind"), std::string::npos) << err;
}

TEST(HttpListen, SixtyFourConnectsCompleteBeforeAnyAccept) {
  ServerOptions o;
  o.port = 0;
  o.dashboard_dir = std::string(SIEVE_SOURCE_DIR) + "/dashboard";
  o.openapi_path = std::string(SIEVE_SOURCE_DIR) + "/api/openapi.yaml";
  Server server(o);
  std::string err;
  ASSERT_TRUE(server.bind(&err)) << err;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(server.port()));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::vector<pollfd> fds;
  for (int i = 0; i < 64; ++i) {
    int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    ASSERT_GE(fd, 0);
    ::fcntl(fd, F_SETFL, O_NONBLOCK);
    int rc = ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
    ASSERT_TRUE(rc == 0 || errno == EINPROGRESS) << std::strerror(errno);
    fds.push_back({fd, POLLOUT, 0});
  }
  int connected = 0;
  for (auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
       std::chrono::steady_clock::now() < deadline && connected < 64;) {
    ::poll(fds.data(), fds.size(), 50);
    connected = 0;
    for (auto& p : fds) {
      int e = -1;
      socklen_t len = sizeof e;
      if ((p.revents & POLLOUT) && ::getsockopt(p.fd, SOL_SOCKET, SO_ERROR, &e, &len) == 0 && e == 0) ++connected;
    }
  }
  for (auto& p : fds) ::close(p.fd);
  EXPECT_EQ(connected, 64);
}

TEST_F(Http, HealthReadyModel) {
  auto c = srv_->client();
  auto h = c.Get("/v1/health");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  EXPECT_EQ(json::parse(h->body)["status"], "ok");
  auto r = c.Get("/v1/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  auto m = c.Get("/v1/model");
  ASSERT_TRUE(m);
  ASSERT_EQ(m->status, 200);
  auto j = json::parse(m->body);
  EXPECT_EQ(j["cameras"].size(), 2u);
  EXPECT_EQ(j["cameras"][0]["name"], "front");
  EXPECT_EQ(j["cameras"][0]["height"], 64);
  EXPECT_EQ(j["action"]["dim"], 4);
  EXPECT_EQ(j["action"]["chunk"], 4);
  EXPECT_EQ(j["state"]["dim"], 4);
  EXPECT_EQ(j["tokens"]["total"], 128);
  EXPECT_EQ(j["objectives"], json({"efficiency", "safety"}));
  EXPECT_EQ(j["preference_words"].size(), 5u);
  EXPECT_EQ(j["trained"], false);
  EXPECT_EQ(j["evaluation"]["episodes"], 14);  // from the manifest beside the checkpoint
  EXPECT_EQ(j["evaluation"]["success_rate"], 0.5);
  EXPECT_EQ(j["architecture"]["head"], "film");
  EXPECT_EQ(j["architecture"]["d_model"], sieve::policy::PolicyConfig{}.d_model);
  EXPECT_EQ(j["hash"].get<std::string>().rfind("sha256:", 0), 0u);
  EXPECT_GE(j["forward_ms_by_k"].size(), 5u);
  auto d = c.Get("/");
  ASSERT_TRUE(d);
  EXPECT_EQ(d->status, 200);
  EXPECT_NE(d->body.find("<html"), std::string::npos);
}

TEST_F(Http, ActJsonAnswersEverything) {
  auto c = srv_->client();
  json b = act_body("open the drawer very carefully");
  b["keep_ratio"] = 0.25;
  b["request_id"] = "req-42";
  b["seed"] = 9;
  auto r = c.Post("/v1/act", b.dump(), "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  auto j = json::parse(r->body);
  EXPECT_EQ(j["request_id"], "req-42");
  EXPECT_EQ(r->get_header_value("X-Request-Id"), "req-42");
  ASSERT_EQ(j["actions"].size(), 4u);
  for (auto& step : j["actions"]) {
    ASSERT_EQ(step.size(), 4u);
    for (auto& a : step) {
      EXPECT_GE(a.get<double>(), -1.0);
      EXPECT_LE(a.get<double>(), 1.0);
    }
  }
  EXPECT_EQ(j["instruction"]["task"], "open the drawer");
  EXPECT_NEAR(j["preference"]["weights"][0].get<double>(), 0.15, 1e-9);
  EXPECT_EQ(j["preference"]["source"], "words");
  EXPECT_EQ(j["preference"]["matched"][0]["canonical"], "carefully");
  EXPECT_EQ(j["pruning"]["k"], 32);
  EXPECT_EQ(j["pruning"]["total_tokens"], 128);
  EXPECT_EQ(j["pruning"]["kept_indices"].size(), 32u);
  EXPECT_EQ(j["pruning"]["scores"].size(), 128u);
  int masked = 0;
  for (auto& cam : {"front", "wrist"}) {
    auto& m = j["pruning"]["cameras"][cam]["mask"];
    ASSERT_EQ(m.size(), 8u);
    for (auto& row : m)
      for (auto& v : row) masked += v.get<int>();
  }
  EXPECT_EQ(masked, 32);
  EXPECT_EQ(j["seed"], 9);
  EXPECT_TRUE(j["log_prob"].is_null());
  for (auto* k : {"queue", "decode", "forward", "total"}) EXPECT_GE(j["timing_ms"][k].get<double>(), 0.0);
  // Deterministic: the same request gives the same actions and the same kept set.
  auto r2 = c.Post("/v1/act", b.dump(), "application/json");
  ASSERT_TRUE(r2);
  auto j2 = json::parse(r2->body);
  EXPECT_EQ(j2["actions"], j["actions"]);
  EXPECT_EQ(j2["pruning"]["kept_indices"], j["pruning"]["kept_indices"]);
  // The preference changes the action (FiLM is the identity at init, but the head input
  // includes the preference encoder only through FiLM: so at init actions may not change).
  // Sampled with a seed: reproducible, with a log-probability.
  b["deterministic"] = false;
  auto s1 = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  auto s2 = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  EXPECT_EQ(s1["actions"], s2["actions"]);
  EXPECT_TRUE(s1["log_prob"].is_number());
  EXPECT_NE(s1["actions"], j["actions"]);
  // Explicit weights win over words.
  b["preference"] = {0.8, 0.2};
  auto e = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  EXPECT_EQ(e["preference"]["source"], "explicit");
  EXPECT_NEAR(e["preference"]["weights"][0].get<double>(), 0.8, 1e-9);
}

TEST_F(Http, KeepTokensAndLatencyBudget) {
  auto c = srv_->client();
  json b = act_body();
  b["keep_tokens"] = 7;
  auto j = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  EXPECT_EQ(j["pruning"]["k"], 7);
  EXPECT_EQ(j["pruning"]["budget_source"], "keep_tokens");
  b.erase("keep_tokens");
  b["latency_budget_ms"] = 1e5;
  j = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  EXPECT_EQ(j["pruning"]["k"], 128);
  EXPECT_EQ(j["pruning"]["budget_source"], "latency_budget");
  EXPECT_TRUE(j["pruning"]["budget_met"].get<bool>());
  b["latency_budget_ms"] = 1e-3;
  j = json::parse(c.Post("/v1/act", b.dump(), "application/json")->body);
  EXPECT_EQ(j["pruning"]["k"], 1);
  EXPECT_FALSE(j["pruning"]["budget_met"].get<bool>());
}

TEST_F(Http, MultipartOverlayAndOpenVla) {
  auto c = srv_->client();
  httplib::MultipartFormDataItems items = {
      {"front", png_bytes(64, 64, 1), "front.png", "image/png"},
      {"instruction", "press the button quickly", "", ""},
      {"keep_ratio", "0.5", "", ""}};
  auto r = c.Post("/v1/act", items);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  auto j = json::parse(r->body);
  EXPECT_EQ(j["instruction"]["task"], "press the button");
  EXPECT_NEAR(j["preference"]["weights"][0].get<double>(), 0.9, 1e-9);
  EXPECT_EQ(j["pruning"]["k"], 64);
  EXPECT_FALSE(j["warnings"].empty());  // wrist missing
  auto ov = c.Post("/v1/act/overlay", items);
  ASSERT_TRUE(ov);
  ASSERT_EQ(ov->status, 200);
  EXPECT_EQ(ov->get_header_value("Content-Type"), "image/png");
  auto hdr = sniff_image(ov->body);
  ASSERT_TRUE(hdr);
  EXPECT_EQ(hdr->height, 256);
  EXPECT_EQ(ov->get_header_value("X-Sieve-Kept"), "64/128");
  // OpenVLA: json-numpy image of any size, single action back; double-encoded too.
  std::string px(224 * 224 * 3, '\x40');
  json img = {{"__numpy__", base64_encode(px)}, {"dtype", "|u1"}, {"shape", {224, 224, 3}}};
  json ob = {{"image", img}, {"instruction", "open the drawer"}, {"unnorm_key", "bridge_orig"}};
  auto o = c.Post("/act", ob.dump(), "application/json");
  ASSERT_TRUE(o);
  ASSERT_EQ(o->status, 200) << o->body;
  auto oj = json::parse(o->body);
  EXPECT_EQ(oj["dtype"], "<f4");
  EXPECT_EQ(oj["shape"], json({4}));
  EXPECT_EQ(base64_decode(oj["__numpy__"].get<std::string>(), "x").size(), 16u);
  auto o2 = c.Post("/act", json{{"encoded", ob.dump()}}.dump(), "application/json");
  ASSERT_TRUE(o2);
  ASSERT_EQ(o2->status, 200);
  auto inner = json::parse(json::parse(o2->body).get<std::string>());
  EXPECT_EQ(inner, oj);
  ob["return_chunk"] = true;
  auto o3 = json::parse(c.Post("/act", ob.dump(), "application/json")->body);
  ASSERT_TRUE(o3.is_array());
  EXPECT_EQ(o3.size(), 4u);
  EXPECT_EQ(o3[0], oj);
}

TEST_F(Http, FiftyHostileRequestsGetJsonErrorsAndTheServerStaysHealthy) {
  auto c = srv_->client();
  const std::string good_png = base64_encode(png_bytes(64, 64));
  auto body = [&](const std::function<void(json&)>& f) {
    json b = act_body();
    f(b);
    return b.dump();
  };
  struct Case {
    std::string name, method, path, body, content_type;
    int status;
  };
  std::vector<Case> cases = {
      {"empty body", "POST", "/v1/act", "", "application/json", 400},
      {"truncated JSON", "POST", "/v1/act", "{\"instruction\": \"open", "application/json", 400},
      {"truncated JSON 2", "POST", "/v1/act", act_body().dump().substr(0, 100), "application/json", 400},
      {"JSON array", "POST", "/v1/act", "[1,2]", "application/json", 400},
      {"JSON string", "POST", "/v1/act", "\"hi\"", "application/json", 400},
      {"NaN", "POST", "/v1/act", "{\"instruction\":\"x\",\"keep_ratio\":NaN}", "application/json", 400},
      {"Infinity", "POST", "/v1/act", "{\"instruction\":\"x\",\"keep_ratio\":Infinity}", "application/json", 400},
      {"-Infinity", "POST", "/v1/act", "{\"instruction\":\"x\",\"state\":[-Infinity]}", "application/json", 400},
      {"overflow", "POST", "/v1/act", "{\"instruction\":\"x\",\"images\":{},\"keep_ratio\":1e999}", "application/json", 400},
      {"binary garbage", "POST", "/v1/act", std::string("\x00\xff\xfe\x01", 4), "application/json", 400},
      {"invalid utf8 string", "POST", "/v1/act", "{\"instruction\":\"\xff\xfe\"}", "application/json", 400},
      {"deep nesting", "POST", "/v1/act", std::string(5000, '[') + std::string(5000, ']'), "application/json", 400},
      {"instruction number", "POST", "/v1/act", body([](json& b) { b["instruction"] = 3; }), "application/json", 400},
      {"instruction null", "POST", "/v1/act", body([](json& b) { b["instruction"] = nullptr; }), "application/json", 400},
      {"no instruction", "POST", "/v1/act", body([](json& b) { b.erase("instruction"); }), "application/json", 400},
      {"empty instruction", "POST", "/v1/act", body([](json& b) { b["instruction"] = ""; }), "application/json", 400},
      {"blank instruction", "POST", "/v1/act", body([](json& b) { b["instruction"] = "  \t "; }), "application/json", 400},
      {"only preference words", "POST", "/v1/act", body([](json& b) { b["instruction"] = "very carefully"; }), "application/json", 400},
      {"long instruction", "POST", "/v1/act", body([](json& b) { b["instruction"] = std::string(100000, 'a'); }), "application/json", 400},
      {"no images", "POST", "/v1/act", body([](json& b) { b.erase("images"); }), "application/json", 400},
      {"images empty", "POST", "/v1/act", body([](json& b) { b["images"] = json::object(); }), "application/json", 400},
      {"images list", "POST", "/v1/act", body([&](json& b) { b["images"] = json::array({good_png}); }), "application/json", 400},
      {"image number", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = 1; }), "application/json", 400},
      {"bad base64", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = "@@@@"; }), "application/json", 400},
      {"truncated base64", "POST", "/v1/act", body([&](json& b) { b["images"]["front"] = good_png.substr(0, good_png.size() / 8 * 4); }), "application/json", 422},
      {"not an image", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = base64_encode("hello world"); }), "application/json", 422},
      {"PNG header + garbage", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = base64_encode(fake_png_header(64, 64)); }), "application/json", 422},
      {"20000x20000 header", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = base64_encode(fake_png_header(20000, 20000)); }), "application/json", 422},
      {"JPEG magic only", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = base64_encode(std::string("\xff\xd8\xff\xe0\x00\x10JFIF", 10)); }), "application/json", 422},
      {"wrong size", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = base64_encode(png_bytes(32, 48)); }), "application/json", 422},
      {"unknown camera", "POST", "/v1/act", body([&](json& b) { b["images"]["top"] = good_png; }), "application/json", 422},
      {"raw wrong bytes", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = {{"data", base64_encode("abc")}, {"shape", {64, 64, 3}}}; }), "application/json", 422},
      {"raw 4 channels", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = {{"data", base64_encode(std::string(64 * 64 * 4, 'a'))}, {"shape", {64, 64, 4}}}; }), "application/json", 422},
      {"raw float dtype", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = {{"data", base64_encode(std::string(12, 'a'))}, {"shape", {1, 1, 3}}, {"dtype", "float32"}}; }), "application/json", 422},
      {"negative keep", "POST", "/v1/act", body([](json& b) { b["keep_ratio"] = -0.5; }), "application/json", 400},
      {"zero keep", "POST", "/v1/act", body([](json& b) { b["keep_ratio"] = 0; }), "application/json", 400},
      {"huge keep", "POST", "/v1/act", body([](json& b) { b["keep_ratio"] = 1e300; }), "application/json", 400},
      {"keep string", "POST", "/v1/act", body([](json& b) { b["keep_ratio"] = "0.5"; }), "application/json", 400},
      {"keep tokens 0", "POST", "/v1/act", body([](json& b) { b["keep_tokens"] = 0; }), "application/json", 400},
      {"keep tokens huge", "POST", "/v1/act", body([](json& b) { b["keep_tokens"] = 100000; }), "application/json", 400},
      {"keep both", "POST", "/v1/act", body([](json& b) { b["keep_tokens"] = 4; b["keep_ratio"] = 0.5; }), "application/json", 400},
      {"state short", "POST", "/v1/act", body([](json& b) { b["state"] = {1, 2}; }), "application/json", 422},
      {"state string", "POST", "/v1/act", body([](json& b) { b["state"] = "1,2,3,4"; }), "application/json", 400},
      {"state huge list", "POST", "/v1/act", body([](json& b) { b["state"] = json(std::vector<double>(1000, 0.0)); }), "application/json", 400},
      {"preference 3", "POST", "/v1/act", body([](json& b) { b["preference"] = {0.2, 0.3, 0.5}; }), "application/json", 400},
      {"preference negative", "POST", "/v1/act", body([](json& b) { b["preference"] = {-1, 2}; }), "application/json", 400},
      {"preference zero", "POST", "/v1/act", body([](json& b) { b["preference"] = {0, 0}; }), "application/json", 400},
      {"preference override malformed", "POST", "/v1/act", body([](json& b) { b["instruction"] = "open [w=0.5]"; }), "application/json", 400},
      {"preference override unclosed", "POST", "/v1/act", body([](json& b) { b["instruction"] = "open the drawer [w=0.2,0.8"; }), "application/json", 400},
      {"state beyond float", "POST", "/v1/act", body([](json& b) { b["state"] = {1e308, 0, 0, 0}; }), "application/json", 400},
      {"empty nested-list image", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = json::array({json::array()}); b["resize"] = true; }), "application/json", 400},
      {"numpy unknown key", "POST", "/v1/act", body([](json& b) { b["images"]["front"] = {{"__numpy__", "AAAA"}, {"dtype", "|u1"}, {"shape", {1, 1, 3}}, {"junk", 1}}; }), "application/json", 400},
      {"openvla empty nested list", "POST", "/act", "{\"instruction\":\"x\",\"image\":[[]]}", "application/json", 400},
      {"seed negative", "POST", "/v1/act", body([](json& b) { b["seed"] = -5; }), "application/json", 400},
      {"seed string", "POST", "/v1/act", body([](json& b) { b["seed"] = "5"; }), "application/json", 400},
      {"deterministic int", "POST", "/v1/act", body([](json& b) { b["deterministic"] = 1; }), "application/json", 400},
      {"budget negative", "POST", "/v1/act", body([](json& b) { b["latency_budget_ms"] = -1; }), "application/json", 400},
      {"request id control", "POST", "/v1/act", body([](json& b) { b["request_id"] = "a\nb"; }), "application/json", 400},
      {"unknown field", "POST", "/v1/act", body([](json& b) { b["keep"] = 0.5; }), "application/json", 400},
      {"text/plain", "POST", "/v1/act", act_body().dump(), "text/plain", 415},
      {"xml", "POST", "/v1/act", "<a/>", "application/xml", 415},
      {"no content type", "POST", "/v1/act", act_body().dump(), "", 415},
      {"openvla text/plain", "POST", "/act", "{}", "text/plain", 415},
      {"openvla empty", "POST", "/act", "{}", "application/json", 400},
      {"openvla encoded not string", "POST", "/act", "{\"encoded\": 5}", "application/json", 400},
      {"openvla encoded garbage", "POST", "/act", "{\"encoded\": \"{oops\"}", "application/json", 400},
      {"openvla bad numpy", "POST", "/act", "{\"instruction\":\"x\",\"image\":{\"__numpy__\":5}}", "application/json", 400},
      {"openvla ragged list", "POST", "/act", "{\"instruction\":\"x\",\"image\":[[[1,2,3]],[[1,2]]]}", "application/json", 400},
      {"openvla pixel 300", "POST", "/act", "{\"instruction\":\"x\",\"image\":[[[1,2,300]]]}", "application/json", 400},
      {"unknown route", "GET", "/v1/nothing", "", "", 404},
      {"unknown deep route", "GET", "/v1/act/../../etc/passwd", "", "", 404},
      {"GET on act", "GET", "/v1/act", "", "", 405},
      {"DELETE on model", "DELETE", "/v1/model", "", "", 405},
      {"PUT on health", "PUT", "/v1/health", "x", "text/plain", 405},
      {"POST on metrics", "POST", "/metrics", "{}", "application/json", 405},
      {"body over limit", "POST", "/v1/act", std::string(2u << 20, 'x'), "application/json", 413},
      {"10 MB instruction", "POST", "/v1/act", "{\"instruction\":\"" + std::string(10u << 20, 'a') + "\"}", "application/json", 413},
  };
  ASSERT_GE(cases.size(), 50u);
  for (auto& k : cases) {
    httplib::Result r = [&] {
      httplib::Headers hdr;
      if (k.method == "GET") return c.Get(k.path.c_str());
      if (k.method == "DELETE") return c.Delete(k.path.c_str());
      if (k.method == "PUT") return c.Put(k.path.c_str(), k.body, k.content_type.c_str());
      if (k.content_type.empty()) {
        httplib::Request req;
        req.method = "POST";
        req.path = k.path;
        req.body = k.body;
        return c.send(req);
      }
      return c.Post(k.path.c_str(), k.body, k.content_type.c_str());
    }();
    expect_error_shape(r, k.status, k.name);
    auto h = c.Get("/v1/health");
    ASSERT_TRUE(h) << "after " << k.name;
    ASSERT_EQ(h->status, 200) << "after " << k.name;
  }
  // Malformed multipart bodies.
  httplib::MultipartFormDataItems bad_img = {{"front", "GIF89a", "f.gif", "image/gif"}, {"instruction", "open", "", ""}};
  expect_error_shape(c.Post("/v1/act", bad_img), 422, "multipart gif");
  httplib::MultipartFormDataItems huge = {{"front", fake_png_header(20000, 20000), "f.png", "image/png"}, {"instruction", "open", "", ""}};
  expect_error_shape(c.Post("/v1/act", huge), 422, "multipart 20000x20000");
  httplib::MultipartFormDataItems bad_field = {{"instruction", "open", "", ""}, {"keep_ratio", "abc", "", ""}};
  expect_error_shape(c.Post("/v1/act", bad_field), 400, "multipart keep abc");
  expect_error_shape(c.Post("/v1/act", "--xyz\r\ngarbage", "multipart/form-data; boundary=xyz"), 400, "broken multipart");
  // a chunked body, which httplib would read past the body limit, is refused on its headers,
  // before any of it is read (sent by hand: the answer comes before the body)
  {
    std::string got = raw_exchange(srv_->port, "POST /v1/act HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                                               "Transfer-Encoding: chunked\r\n\r\n");
    EXPECT_EQ(got.rfind("HTTP/1.1 411", 0), 0u) << got.substr(0, 200);
    auto body = got.find("\r\n\r\n");
    ASSERT_NE(body, std::string::npos) << got;
    auto j = json::parse(got.substr(body + 4), nullptr, false);
    ASSERT_TRUE(j.is_object()) << got;
    EXPECT_EQ(j["error"]["code"], 411);
    EXPECT_EQ(c.Get("/v1/health")->status, 200);
  }
  // a POST with no body at all (curl -X POST without -d) is told what is missing, and a
  // method the server does not implement is 501, not httplib's bare 400
  for (auto [request, status, says] : std::vector<std::tuple<std::string, int, std::string>>{
           {"POST /v1/act HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\r\n", 411, "Content-Length"},
           {"TRACE /v1/act HTTP/1.1\r\nHost: x\r\n\r\n", 501, "TRACE"},
           {"CONNECT /v1/act HTTP/1.1\r\nHost: x\r\n\r\n", 501, "CONNECT"}}) {
    std::string got = raw_exchange(srv_->port, request);
    SCOPED_TRACE(request.substr(0, 12));
    EXPECT_EQ(got.rfind("HTTP/1.1 " + std::to_string(status), 0), 0u) << got.substr(0, 200);
    auto body = got.find("\r\n\r\n");
    ASSERT_NE(body, std::string::npos) << got;
    auto j = json::parse(got.substr(body + 4), nullptr, false);
    ASSERT_TRUE(j.is_object()) << got;
    EXPECT_EQ(j["error"]["code"], status);
    EXPECT_NE(j["error"]["message"].get<std::string>().find(says), std::string::npos) << j.dump();
  }
  EXPECT_EQ(c.Get("/v1/health")->status, 200);
  EXPECT_EQ(c.Get("/v1/ready")->status, 200);
}

TEST_F(Http, MetricsCountRequestsAndBatches) {
  // 16 concurrent clients: the engine must batch some of them.
  std::vector<std::thread> ts;
  std::atomic<int> ok{0};
  for (int i = 0; i < 16; ++i)
    ts.emplace_back([&] {
      auto c = srv_->client();
      for (int n = 0; n < 4; ++n) {
        auto r = c.Post("/v1/act", act_body().dump(), "application/json");
        if (r && r->status == 200) ++ok;
      }
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(ok.load(), 64);
  auto c = srv_->client();
  c.Get("/metrics");  // counted in the next scrape
  auto m = c.Get("/metrics");
  ASSERT_TRUE(m);
  ASSERT_EQ(m->status, 200);
  EXPECT_NE(m->get_header_value("Content-Type").find("text/plain"), std::string::npos);
  const std::string& t = m->body;
  EXPECT_NE(t.find("sieve_http_requests_total{route=\"/v1/act\",method=\"POST\",status=\"200\"}"), std::string::npos);
  EXPECT_NE(t.find("sieve_act_stage_seconds_bucket{stage=\"forward\""), std::string::npos);
  EXPECT_NE(t.find("sieve_model_ready 1"), std::string::npos);
  EXPECT_NE(t.find("sieve_http_requests_total{route=\"/metrics\",method=\"GET\",status=\"200\"}"), std::string::npos);
  EXPECT_EQ(t.find("status=\"-1\""), std::string::npos);
  // Batches bigger than one happened: fewer executions than requests.
  auto count_of = [&](const std::string& name) {
    size_t p = t.find(name + " ");
    return p == std::string::npos ? -1.0 : std::stod(t.substr(p + name.size() + 1));
  };
  double batches = count_of("sieve_batch_size_count"), reqs = count_of("sieve_batch_size_sum");
  EXPECT_GT(batches, 0);
  EXPECT_GT(reqs, batches) << "no request was batched with another";
}

TEST_F(Http, CorsAllowlist) {
  auto c = srv_->client();
  auto ok = c.Get("/v1/health", {{"Origin", "http://allowed.example"}});
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->get_header_value("Access-Control-Allow-Origin"), "http://allowed.example");
  auto no = c.Get("/v1/health", {{"Origin", "http://evil.example"}});
  ASSERT_TRUE(no);
  EXPECT_FALSE(no->has_header("Access-Control-Allow-Origin"));
  auto pre = c.Options("/v1/act", {{"Origin", "http://allowed.example"}, {"Access-Control-Request-Method", "POST"}});
  ASSERT_TRUE(pre);
  EXPECT_EQ(pre->status, 204);
  EXPECT_NE(pre->get_header_value("Access-Control-Allow-Methods").find("POST"), std::string::npos);
}

TEST(HttpAuth, KeyRequiredExceptForProbesAndDashboard) {
  Running s({"s3cret-key"}, true);
  auto c = s.client();
  EXPECT_EQ(c.Get("/v1/health")->status, 200);
  EXPECT_EQ(c.Get("/v1/ready")->status, 200);
  EXPECT_EQ(c.Get("/")->status, 200);
  expect_error_shape(c.Get("/v1/model"), 401, "no key");
  expect_error_shape(c.Get("/metrics"), 401, "metrics no key");
  expect_error_shape(c.Get("/v1/model", {{"Authorization", "Bearer wrong"}}), 401, "wrong key");
  expect_error_shape(c.Post("/v1/act", "{}", "application/json"), 401, "act no key");
  EXPECT_EQ(c.Get("/v1/model", {{"Authorization", "Bearer s3cret-key"}})->status, 200);
  EXPECT_EQ(c.Get("/v1/model", {{"X-Api-Key", "s3cret-key"}})->status, 200);
}

TEST(HttpReadiness, NotReadyUntilAttached) {
  Running s({}, false);
  auto c = s.client();
  EXPECT_EQ(c.Get("/v1/health")->status, 200);
  auto r = c.Get("/v1/ready");
  expect_error_shape(r, 503, "ready before model");
  EXPECT_EQ(r->get_header_value("Retry-After"), "1");
  expect_error_shape(c.Post("/v1/act", "{}", "application/json"), 503, "act before model");
  expect_error_shape(c.Get("/v1/model"), 503, "model before model");
}

}  // namespace

TEST(HttpQueue, FullQueueIs429JsonAndTheServerStaysHealthy) {
  // A queue of one and a held engine: the first act request waits in the queue, so
  // concurrent ones must each be answered 429 with the JSON error shape and Retry-After.
  EngineOptions eo;
  eo.queue_capacity = 1;
  Running srv({}, true, 1u << 20, eo);
  const std::string body = json{{"instruction", "open the drawer"},
                                {"images", {{"front", base64_encode(png_bytes(64, 64, 1))},
                                            {"wrist", base64_encode(png_bytes(64, 64, 2))}}},
                                {"state", {0.0, 0.5, 0.2, 1.0}}}
                               .dump();
  srv.engine->hold(true);
  std::optional<httplib::Result> first;
  std::thread waiting([&] { first.emplace(srv.client().Post("/v1/act", body, "application/json")); });
  for (int i = 0; i < 2000 && srv.engine->queue_depth() < 1; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  ASSERT_EQ(srv.engine->queue_depth(), 1u);
  constexpr int kConcurrent = 6;
  std::vector<std::optional<httplib::Result>> rejected(kConcurrent);
  std::vector<std::thread> ts;
  for (int i = 0; i < kConcurrent; ++i)
    ts.emplace_back([&, i] { rejected[i].emplace(srv.client().Post("/v1/act", body, "application/json")); });
  for (auto& t : ts) t.join();
  int n429 = 0;
  for (int i = 0; i < kConcurrent; ++i) {
    const httplib::Result& r = *rejected[i];
    expect_error_shape(r, 429, "request " + std::to_string(i) + " behind a full queue");
    if (!r) continue;
    n429 += r->status == 429;
    EXPECT_EQ(json::parse(r->body, nullptr, false)["error"]["type"], "queue_full_error");
    EXPECT_FALSE(r->get_header_value("Retry-After").empty());
  }
  EXPECT_EQ(n429, kConcurrent);
  // Probes and metrics do not wait for the held model.
  auto c = srv.client();
  auto h = c.Get("/v1/health");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  auto m = c.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("sieve_queue_full_total " + std::to_string(kConcurrent)), std::string::npos);
  EXPECT_NE(m->body.find("status=\"429\""), std::string::npos);
  // Released, the queued request is answered and new ones are served again.
  srv.engine->hold(false);
  waiting.join();
  ASSERT_TRUE(first && *first);
  EXPECT_EQ((*first)->status, 200) << (*first)->body.substr(0, 200);
  auto again = c.Post("/v1/act", body, "application/json");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 200);
  EXPECT_EQ(c.Get("/v1/ready")->status, 200);
}
