// Unit tests of the server's pieces without HTTP: image codecs and header sniffing, request
// parsing (JSON, multipart, OpenVLA json-numpy), validation against the model, the engine's
// queue / batching / latency-budget logic, metrics rendering, API-key comparison.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <limits>
#include <thread>

#include "image/png.h"
#include "server/act.h"
#include "server/api_error.h"
#include "server/engine.h"
#include "server/image_codec.h"
#include "server/metrics.h"
#include "server/server.h"
#include "tests/server/fixtures.h"

using namespace sieve::server;
using nlohmann::json;

namespace {

std::string png_bytes(int w, int h, int seed = 0) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 4 + seed), uchar(y * 4), uchar(seed));
  return sieve::image::encode_png(m);
}

std::string jpeg_bytes(int w, int h) {
  cv::Mat m(h, w, CV_8UC3, cv::Scalar(10, 200, 30));
  std::vector<uchar> out;
  cv::imencode(".jpg", m, out);
  return std::string(out.begin(), out.end());
}

// A PNG signature + IHDR claiming w x h, then garbage.
std::string fake_png_header(uint32_t w, uint32_t h) {
  std::string s("\x89PNG\r\n\x1a\n", 8);
  s += std::string("\0\0\0\x0dIHDR", 8);
  for (uint32_t v : {w, h})
    for (int i = 3; i >= 0; --i) s += static_cast<char>((v >> (8 * i)) & 0xFF);
  s += std::string("\x08\x02\0\0\0garbagegarbage", 19);
  return s;
}

int status_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ApiError& e) {
    return e.status;
  }
  return 0;
}

TEST(Base64, RoundTripAndErrors) {
  for (const std::string& s : std::vector<std::string>{"", "a", "ab", "abc", "abcd", std::string("\0\xff\x10", 3)}) {
    EXPECT_EQ(base64_decode(base64_encode(s), "x"), s);
  }
  EXPECT_EQ(base64_decode("aGVsbG8=", "x"), "hello");
  EXPECT_EQ(base64_decode("aGVs\nbG8", "x"), "hello");
  EXPECT_EQ(base64_decode("data:image/png;base64,aGVsbG8=", "x"), "hello");
  EXPECT_EQ(status_of([] { base64_decode("aGVs*bG8=", "x"); }), 400);
  EXPECT_EQ(status_of([] { base64_decode("aGVsbG8=x", "x"); }), 400);  // data after padding
  EXPECT_EQ(status_of([] { base64_decode("a", "x"); }), 400);          // truncated
  EXPECT_EQ(status_of([] { base64_decode("data:image/png,abc", "x"); }), 400);
}

TEST(ImageCodec, SniffsPngAndJpegSizes) {
  auto p = sniff_image(png_bytes(64, 48));
  ASSERT_TRUE(p);
  EXPECT_EQ(p->format, "png");
  EXPECT_EQ(p->width, 64);
  EXPECT_EQ(p->height, 48);
  auto j = sniff_image(jpeg_bytes(40, 24));
  ASSERT_TRUE(j);
  EXPECT_EQ(j->format, "jpeg");
  EXPECT_EQ(j->width, 40);
  EXPECT_EQ(j->height, 24);
  EXPECT_FALSE(sniff_image("GIF89a......................"));
  EXPECT_FALSE(sniff_image(std::string("\x89PNG\r\n\x1a\n", 8)));  // truncated
  EXPECT_FALSE(sniff_image(std::string("\xff\xd8\xff", 3)));
}

TEST(ImageCodec, HugeHeaderIsRefusedBeforeDecoding) {
  auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(status_of([] { decode_image(fake_png_header(20000, 20000), 1024, "front"); }), 422);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(100));
  EXPECT_EQ(status_of([] { decode_image(fake_png_header(0, 10), 1024, "front"); }), 422);
  EXPECT_EQ(status_of([] { decode_image(fake_png_header(64, 64), 1024, "front"); }), 422);  // garbage body
  EXPECT_EQ(status_of([] { decode_image("not an image", 1024, "front"); }), 422);
  std::string trunc = png_bytes(64, 64);
  trunc.resize(trunc.size() / 2);
  EXPECT_EQ(status_of([&] { decode_image(trunc, 1024, "front"); }), 422);
}

TEST(ImageCodec, DecodesToRgb) {
  cv::Mat m = decode_image(png_bytes(8, 4, 7), 1024, "x");
  ASSERT_EQ(m.cols, 8);
  ASSERT_EQ(m.rows, 4);
  // encode_png took RGB; decode gives RGB back: pixel (0,0) = (seed, 0, seed)
  auto px = m.at<cv::Vec3b>(0, 0);
  EXPECT_EQ(px[0], 7);
  EXPECT_EQ(px[1], 0);
  EXPECT_EQ(px[2], 7);
  cv::Mat j = decode_image(jpeg_bytes(16, 16), 1024, "x");
  EXPECT_EQ(j.cols, 16);
  EXPECT_EQ(status_of([] { raw_image(std::string(10, '\0'), 2, 2, 3, 1024, "x"); }), 422);
  EXPECT_EQ(raw_image(std::string(12, '\x05'), 2, 2, 3, 1024, "x").at<cv::Vec3b>(1, 1)[2], 5);
}

TEST(ParseAct, Json) {
  Limits lim;
  std::string img = base64_encode(png_bytes(64, 64));
  auto r = parse_act_json(json{{"instruction", "open the drawer carefully"},
                               {"images", {{"front", img}}},
                               {"state", {0.1, 0.2, 0.3, 1}},
                               {"keep_ratio", 0.5},
                               {"seed", 5},
                               {"deterministic", false},
                               {"request_id", "abc"}}
                              .dump(),
                          lim);
  EXPECT_EQ(r.instruction, "open the drawer carefully");
  EXPECT_EQ(r.images.at("front").cols, 64);
  EXPECT_EQ(*r.keep_ratio, 0.5);
  EXPECT_EQ(*r.seed, 5u);
  EXPECT_FALSE(r.deterministic);
  EXPECT_EQ(r.request_id, "abc");
  // Raw pixels and preference objects.
  auto r2 = parse_act_json(
      json{{"instruction", "x"},
           {"images", {{"front", {{"data", base64_encode(std::string(64 * 64 * 3, '\x10'))}, {"shape", {64, 64, 3}}}}}},
           {"preference", {{"efficiency", 1}, {"safety", 3}}}}
          .dump(),
      lim);
  EXPECT_EQ(r2.images.at("front").at<cv::Vec3b>(3, 3)[0], 0x10);
  EXPECT_EQ((*r2.preference)[1], 3);
}

TEST(ParseAct, HostileJsonIsA400Or422) {
  Limits lim;
  std::string img = base64_encode(png_bytes(64, 64));
  auto base = [&] { return json{{"instruction", "open"}, {"images", {{"front", img}}}}; };
  std::vector<std::pair<std::string, int>> cases = {
      {"", 400}, {"{", 400}, {"{\"instruction\":", 400}, {"[]", 400}, {"null", 400}, {"42", 400},
      {"{\"instruction\": NaN}", 400}, {"{\"instruction\": Infinity}", 400},
      {"{\"images\":{}}", 400}, {"{\"instruction\":\"x\"}", 400},
  };
  auto with = [&](const char* k, json v) {
    json j = base();
    j[k] = v;
    return j.dump();
  };
  cases.push_back({with("instruction", 5), 400});
  cases.push_back({with("instruction", json::array()), 400});
  cases.push_back({with("images", "front"), 400});
  cases.push_back({with("images", {{"front", 5}}), 400});
  cases.push_back({with("images", {{"front", "!!!"}}), 400});
  cases.push_back({with("images", {{"front", base64_encode("garbage")}}), 422});
  cases.push_back({with("images", {{"front", base64_encode(fake_png_header(20000, 20000))}}), 422});
  cases.push_back({with("state", "0,1"), 400});
  cases.push_back({with("state", {1, "a"}), 400});
  cases.push_back({with("keep_ratio", -0.5), 400});
  cases.push_back({with("keep_ratio", 0), 400});
  cases.push_back({with("keep_ratio", 1.5), 400});
  cases.push_back({with("keep_ratio", 1e308 * 10), 400});  // serialises as null
  cases.push_back({with("keep_ratio", "half"), 400});
  cases.push_back({with("keep_tokens", 2.5), 400});
  cases.push_back({with("keep_tokens", -1), 400});
  cases.push_back({with("seed", -1), 400});
  cases.push_back({with("seed", 1.5), 400});
  cases.push_back({with("deterministic", "yes"), 400});
  cases.push_back({with("preference", {1}), 400});  // wrong count is caught by the parser later; type ok
  cases.push_back({with("preference", "fast"), 400});
  cases.push_back({with("preference", {{"speed", 1}}), 400});
  cases.push_back({with("latency_budget_ms", -3), 400});
  cases.push_back({with("request_id", std::string(200, 'x')), 400});
  cases.push_back({with("unknown_field", 1), 400});
  cases.push_back({with("instruction", std::string(5000, 'a')), 400});
  for (auto& [body, want] : cases) {
    int got = status_of([&] { parse_act_json(body, lim); });
    if (body.find("\"preference\":[1]") != std::string::npos) {
      EXPECT_EQ(got, 0);  // shape checked in make_input
      continue;
    }
    EXPECT_EQ(got, want) << body.substr(0, 120);
  }
  // Overflowing numbers parse as infinities in nlohmann: caught as non-finite.
  EXPECT_EQ(status_of([&] {
              parse_act_json("{\"instruction\":\"x\",\"images\":{},\"keep_ratio\":1e999}", lim);
            }),
            400);
}

TEST(ParseAct, MultipartFields) {
  Limits lim;
  std::vector<FormPart> parts = {{"front", "f.png", "image/png", png_bytes(64, 64)},
                                 {"instruction", "", "", "press the button quickly"},
                                 {"state", "", "", "0.1, 0.2, 0.3, 1"},
                                 {"preference", "", "", "[0.2, 0.8]"},
                                 {"keep_tokens", "", "", "16"},
                                 {"deterministic", "", "", "false"}};
  auto r = parse_act_multipart(parts, lim);
  EXPECT_EQ(r.instruction, "press the button quickly");
  EXPECT_EQ(r.state->size(), 4u);
  EXPECT_EQ((*r.preference)[1], 0.8);
  EXPECT_EQ(*r.keep_tokens, 16);
  EXPECT_FALSE(r.deterministic);
  parts.push_back({"bogus", "", "", "1"});
  EXPECT_EQ(status_of([&] { parse_act_multipart(parts, lim); }), 400);
  EXPECT_EQ(status_of([&] { parse_act_multipart({{"front", "f.png", "", png_bytes(8, 8)}}, lim); }), 400);
  EXPECT_EQ(status_of([&] {
              parse_act_multipart({{"instruction", "", "", "x"}, {"keep_ratio", "", "", "nan"}}, lim);
            }),
            400);
}

TEST(ParseAct, OpenVlaJsonNumpyAndDoubleEncoding) {
  Limits lim;
  std::string px(224 * 224 * 3, '\x40');
  json img = {{"__numpy__", base64_encode(px)}, {"dtype", "|u1"}, {"shape", {224, 224, 3}}};
  json body = {{"image", img}, {"instruction", "open the drawer"}, {"unnorm_key", "bridge_orig"}};
  bool dbl = true, chunk = true;
  auto r = parse_act_openvla(body.dump(), lim, &dbl, &chunk);
  EXPECT_FALSE(dbl);
  EXPECT_FALSE(chunk);
  EXPECT_TRUE(r.resize);
  EXPECT_EQ(r.images.at("front").cols, 224);
  auto r2 = parse_act_openvla(json{{"encoded", body.dump()}}.dump(), lim, &dbl, &chunk);
  EXPECT_TRUE(dbl);
  EXPECT_EQ(r2.instruction, "open the drawer");
  // OFT keys.
  json oft = {{"full_image", img}, {"left_wrist_image", img}, {"instruction", "x"}, {"state", {0, 0, 0, 1}},
              {"return_chunk", true}};
  auto r3 = parse_act_openvla(oft.dump(), lim, &dbl, &chunk);
  EXPECT_TRUE(chunk);
  EXPECT_EQ(r3.images.size(), 2u);
  EXPECT_EQ(status_of([&] { parse_act_openvla(json{{"encoded", body.dump()}, {"x", 1}}.dump(), lim, &dbl, &chunk); }), 400);
  json bad = body;
  bad["image"]["shape"] = {10, 10, 3};  // bytes do not match
  EXPECT_EQ(status_of([&] { parse_act_openvla(bad.dump(), lim, &dbl, &chunk); }), 422);
  auto nj = numpy_json({1.5f, -2.f}, {2});
  EXPECT_EQ(nj["dtype"], "<f4");
  std::string raw = base64_decode(nj["__numpy__"].get<std::string>(), "x");
  float f[2];
  std::memcpy(f, raw.data(), 8);
  EXPECT_EQ(f[0], 1.5f);
  EXPECT_EQ(f[1], -2.f);
}

TEST(MakeInput, ValidatesAgainstTheModel) {
  auto e = small_engine();
  sieve::lang::PreferenceParser parser;
  Limits lim;
  ActRequest r;
  r.instruction = "open the drawer carefully";
  r.images["front"] = decode_image(png_bytes(64, 64), 1024, "front");
  r.keep_ratio = 0.25;
  Resolved res;
  InferInput in = make_input(r, *e, parser, 0.5, &res);
  EXPECT_EQ(res.k, 32);
  EXPECT_EQ(res.total_tokens, 128);
  EXPECT_EQ(res.command.instruction, "open the drawer");
  EXPECT_NEAR(in.pref[0], 0.3, 1e-6);
  EXPECT_EQ(in.images.size(), 2u * 64 * 64 * 3);
  EXPECT_EQ(in.state, std::vector<float>(4, 0.f));
  EXPECT_FALSE(res.warnings.empty());  // wrist missing, no state
  auto st = [&](ActRequest q) {
    Resolved rr;
    return status_of([&] { make_input(q, *e, parser, 0.5, &rr); });
  };
  ActRequest q = r;
  q.images["top"] = r.images["front"];
  EXPECT_EQ(st(q), 422);  // unknown camera
  q = r;
  q.images["front"] = decode_image(png_bytes(32, 32), 1024, "f");
  EXPECT_EQ(st(q), 422);  // wrong size
  q.resize = true;
  EXPECT_EQ(st(q), 0);
  q = r;
  q.instruction = "   ";
  EXPECT_EQ(st(q), 400);
  q.instruction = "carefully";
  EXPECT_EQ(st(q), 400);  // no task words left
  q = r;
  q.state = std::vector<double>{1, 2};
  EXPECT_EQ(st(q), 422);
  q = r;
  q.preference = std::vector<double>{1};
  EXPECT_EQ(st(q), 400);
  q = r;
  q.keep_tokens = 129;
  q.keep_ratio.reset();
  EXPECT_EQ(st(q), 400);
  q.keep_ratio = 0.5;
  q.keep_tokens = 3;
  EXPECT_EQ(st(q), 400);  // both
  q = r;
  q.images.clear();
  EXPECT_EQ(st(q), 400);
}

TEST(ActResponse, IsValidJsonThatMatchesTheOutput) {
  // The answer is written as text without a JSON tree: it must parse, escape hostile
  // strings, keep every number exact, and agree with the engine's output.
  auto e = small_engine();
  const auto& cfg = e->model().policy.config();
  sieve::lang::PreferenceParser parser;
  ActRequest r;
  r.instruction = "open the drawer \"very\" carefully \\ \x01 \xff\xfe end";
  r.images["front"] = decode_image(png_bytes(64, 64, 3), 1024, "front");
  r.keep_tokens = 37;
  r.seed = std::numeric_limits<uint64_t>::max();
  r.deterministic = false;
  r.request_id = "id \"quoted\" </script>";
  Resolved res;
  InferInput in = make_input(r, *e, parser, 0.5, &res);
  InferOutput out = e->run_direct(in);
  Timing t{0.25, 1.5};
  std::string text = act_response(r, res, out, *e, t);
  json j = json::parse(text, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << text.substr(0, 400);
  EXPECT_EQ(j["request_id"], r.request_id);
  EXPECT_EQ(j["seed"].get<uint64_t>(), std::numeric_limits<uint64_t>::max());
  EXPECT_EQ(j["pruning"]["noise"]["seed"].get<uint64_t>(), std::numeric_limits<uint64_t>::max());
  EXPECT_EQ(j["instruction"]["task"], res.command.instruction);
  EXPECT_EQ(j["chunk"], cfg.chunk);
  EXPECT_EQ(j["action_dim"], cfg.action_dim);
  ASSERT_EQ(j["actions"].size(), static_cast<size_t>(cfg.chunk));
  for (int h = 0; h < cfg.chunk; ++h)
    for (int a = 0; a < cfg.action_dim; ++a)  // shortest round-trip form: exact as float
      EXPECT_EQ(j["actions"][h][a].get<float>(), out.actions[h * cfg.action_dim + a]);
  ASSERT_TRUE(j["log_prob"].is_number());
  EXPECT_DOUBLE_EQ(j["log_prob"].get<double>(), *out.log_prob);
  EXPECT_EQ(j["pruning"]["k"], 37);
  EXPECT_EQ(j["pruning"]["kept_indices"].get<std::vector<int>>(), out.kept);
  ASSERT_EQ(j["pruning"]["scores"].size(), out.scores.size());
  for (size_t i = 0; i < out.scores.size(); ++i)
    EXPECT_EQ(j["pruning"]["scores"][i].get<float>(), out.scores[i]);
  // Per camera: local indices, their count, and a mask grid with exactly those cells set.
  const int P = cfg.patches_per_view(), side = cfg.patches_per_side();
  size_t total = 0;
  for (auto& cam : camera_names(cfg)) {
    const json& c = j["pruning"]["cameras"][cam];
    ASSERT_TRUE(c.is_object()) << cam;
    auto kept = c["kept"].get<std::vector<int>>();
    EXPECT_EQ(c["kept_count"].get<size_t>(), kept.size());
    ASSERT_EQ(c["mask"].size(), static_cast<size_t>(side));
    int ones = 0;
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x) ones += c["mask"][y][x].get<int>();
    EXPECT_EQ(ones, static_cast<int>(kept.size()));
    for (int l : kept) {
      EXPECT_LT(l, P);
      EXPECT_EQ(c["mask"][l / side][l % side], 1);
    }
    total += kept.size();
  }
  EXPECT_EQ(total, out.kept.size());
  EXPECT_EQ(j["timing_ms"]["decode"], 0.25);
  EXPECT_EQ(j["timing_ms"]["total"], 1.5);
  EXPECT_EQ(j["preference"]["source"], "words");
  EXPECT_EQ(j["preference"]["weights"].size(), 2u);
  EXPECT_FALSE(j["preference"]["matched"].empty());
  EXPECT_TRUE(j["warnings"].is_array());
}

TEST(Engine, BatchesConcurrentRequestsAndMatchesDirect) {
  EngineOptions o;
  o.max_batch = 8;
  auto e = small_engine(o);
  const auto& cfg = e->model().policy.config();
  InferInput in;
  in.images.assign(2 * 64 * 64 * 3, 77);
  in.tokens = e->model().tokenizer.encode("open the drawer", cfg.max_instr_len);
  in.state = {0.1f, 0.2f, 0.3f, 1.f};
  in.pref = {0.3f, 0.7f};
  in.prune.k = 40;
  InferOutput direct = e->run_direct(in);
  EXPECT_EQ(direct.k, 40);
  // Fill the queue while the worker is held, then check that it runs what is queued as
  // batches of at most max_batch and that results are identical to the direct forward
  // regardless of batch composition.
  std::vector<std::future<InferOutput>> futs;
  e->hold(true);
  for (int i = 0; i < 12; ++i) futs.push_back(e->submit(in));
  EXPECT_EQ(e->queue_depth(), 12u);
  e->hold(false);
  int max_batch = 0;
  for (auto& f : futs) {
    auto out = f.get();
    max_batch = std::max(max_batch, out.batch_size);
    ASSERT_EQ(out.actions.size(), direct.actions.size());
    for (size_t i = 0; i < out.actions.size(); ++i) EXPECT_NEAR(out.actions[i], direct.actions[i], 1e-5);
    EXPECT_EQ(out.kept, direct.kept);
  }
  EXPECT_EQ(max_batch, 8);  // 12 queued: a batch of 8, then 4
  // Sampling is seeded: same seed, same action; a log-prob is reported.
  in.deterministic = false;
  in.seed = 11;
  auto s1 = e->submit(in).get();
  auto s2 = e->submit(in).get();
  EXPECT_EQ(s1.actions, s2.actions);
  ASSERT_TRUE(s1.log_prob.has_value());
  EXPECT_TRUE(std::isfinite(*s1.log_prob));
  EXPECT_NE(s1.actions, direct.actions);
}

TEST(Engine, LoneRequestRunsAtOnceAndQueuedOnesBatch) {
  // Continuous batching: a lone request is not held back waiting for company, even while
  // another request is being decoded (an Incoming is alive), and its batch is 1.
  EngineOptions o;
  o.max_wait_us = 500000;  // half a second: a wait would show in the latency
  auto e = small_engine(o);
  const auto& cfg = e->model().policy.config();
  InferInput in;
  in.images.assign(2 * 64 * 64 * 3, 10);
  in.tokens = e->model().tokenizer.encode("press the button", cfg.max_instr_len);
  in.state = {0.f, 0.f, 0.f, 0.f};
  in.pref = {0.5f, 0.5f};
  in.prune.k = 64;
  Engine::Incoming decoding(*e);
  auto t0 = std::chrono::steady_clock::now();
  auto out = e->submit(in).get();
  double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(out.batch_size, 1);
  EXPECT_LT(ms, 250.0) << "a lone request waited for a batch";
}

TEST(Engine, QueueFullIs429AndStoppedIs503) {
  EngineOptions o;
  o.queue_capacity = 0;
  auto e = small_engine(o);
  InferInput in;
  EXPECT_EQ(status_of([&] { e->submit(in); }), 429);
  e->stop();
  EXPECT_EQ(status_of([&] { e->submit(in); }), 503);
}

TEST(Engine, LatencyBudgetPicksLargestFeasibleK) {
  auto e = small_engine();
  auto t = e->timing_table();
  ASSERT_GE(t.size(), 5u);
  EXPECT_EQ(t.front().first, 1);
  EXPECT_EQ(t.back().first, 128);
  bool met = false;
  EXPECT_EQ(e->choose_k(1e6, 128, &met), 128);
  EXPECT_TRUE(met);
  EXPECT_EQ(e->choose_k(1e6, 50, &met), 50);
  EXPECT_EQ(e->choose_k(1e-6, 128, &met), 1);
  EXPECT_FALSE(met);
  // Monotone in the budget.
  int prev = 0;
  for (double b = 0.1; b < 20; b *= 1.5) {
    int k = e->choose_k(b, 128, &met);
    EXPECT_GE(k, prev);
    prev = k;
  }
}

TEST(Metrics, RendersPrometheusText) {
  Metrics m;
  m.request("/v1/act", "POST", 200, 0.004);
  m.request("/v1/act", "POST", 400, 0.0001);
  m.stage("forward", 0.002);
  m.batch(3);
  m.kept_tokens(64);
  m.event("queue_full");
  m.gauge("sieve_queue_depth", "q", [] { return 2.0; });
  std::string t = m.render();
  EXPECT_NE(t.find("sieve_http_requests_total{route=\"/v1/act\",method=\"POST\",status=\"200\"} 1"), std::string::npos);
  EXPECT_NE(t.find("sieve_http_request_duration_seconds_bucket{route=\"/v1/act\",le=\"0.005\"} 2"), std::string::npos);
  EXPECT_NE(t.find("sieve_http_request_duration_seconds_count{route=\"/v1/act\"} 2"), std::string::npos);
  EXPECT_NE(t.find("sieve_batch_size_bucket{le=\"4\"} 1"), std::string::npos);
  EXPECT_NE(t.find("sieve_batch_size_bucket{le=\"2\"} 0"), std::string::npos);
  EXPECT_NE(t.find("sieve_queue_full_total 1"), std::string::npos);
  EXPECT_NE(t.find("sieve_queue_depth 2"), std::string::npos);
  EXPECT_NE(t.find("le=\"+Inf\"} 2"), std::string::npos);
}

TEST(ApiKeys, ConstantTimeMatchAndFile) {
  std::vector<std::string> keys = {"alpha-key", "beta"};
  EXPECT_TRUE(key_matches("alpha-key", keys));
  EXPECT_TRUE(key_matches("beta", keys));
  EXPECT_FALSE(key_matches("alpha-ke", keys));
  EXPECT_FALSE(key_matches("alpha-keyy", keys));
  EXPECT_FALSE(key_matches("", keys));
  EXPECT_FALSE(key_matches("gamma", keys));
  std::string path = testing::TempDir() + "/keys.txt";
  {
    FILE* f = std::fopen(path.c_str(), "w");
    std::fputs("# comment\n\n  k1  \nk2\r\n", f);
    std::fclose(f);
  }
  EXPECT_EQ(read_api_keys(path), (std::vector<std::string>{"k1", "k2"}));
}

}  // namespace
