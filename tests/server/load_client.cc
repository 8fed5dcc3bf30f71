// sieve_load: a bounded load generator and latency benchmark for `sieve serve`, loopback only.
// A program that prints figures (and JSON), not a test.
//
//   sieve_load --port P [--clients 16] [--seconds 10] [--health 0.5] [--keep 0.5] [--pid PID]
//     C connections for S seconds; each request is /v1/health with probability --health,
//     else POST /v1/act (two 64x64 PNGs). Prints per-route p50/p90/p99/max, statuses,
//     act throughput, and the server's RSS before and after when --pid is given.
//   sieve_load --port P --openvla 1 ...
//     The same, with OpenVLA-OFT's POST /act body (json-numpy frames, the chunk back): times
//     Sieve's /act and an OpenVLA-style Python server (clients/openvla_reference_server.py) alike.
//   sieve_load --inprocess CKPT [--keep 0.5] [--n 300]
//     The same act body parsed and validated as the server does, then the forward run
//     directly on this thread: the in-process baseline for the HTTP latency.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "image/png.h"
#include "server/act.h"
#include "server/engine.h"
#include "server/image_codec.h"

// After Eigen (through server/engine.h): httplib's system headers break Eigen's templates.
#include <httplib.h>
#include <map>

using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

std::string png(int seed) {
  cv::Mat m(64, 64, CV_8UC3);
  for (int y = 0; y < 64; ++y)
    for (int x = 0; x < 64; ++x) m.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 4 + seed), uchar(y * 4), uchar(seed * 40));
  return sieve::image::encode_png(m);
}

// The act request of the benchmark: two 64x64 camera images as base64 PNG, or (raw) the
// same pixels as {data, shape} uint8.
std::string act_body(double keep, bool raw = false) {
  json images;
  for (auto [cam, seed] : {std::pair<const char*, int>{"front", 1}, {"wrist", 2}}) {
    if (!raw) {
      images[cam] = sieve::server::base64_encode(png(seed));
      continue;
    }
    cv::Mat m = sieve::server::decode_image(png(seed), 1024, cam);
    images[cam] = {{"data", sieve::server::base64_encode(std::string_view(reinterpret_cast<const char*>(m.data), m.total() * 3))},
                   {"shape", {m.rows, m.cols, 3}}};
  }
  return json{{"instruction", "open the drawer carefully"},
              {"images", images},
              {"state", {0.0, 0.5, 0.2, 1.0}},
              {"keep_ratio", keep},
              {"seed", 1}}
      .dump();
}

// The same pixels and instruction as OpenVLA-OFT's `POST /act` body (json-numpy uint8 frames,
// the whole chunk back): what Sieve's /act and a Python peer (clients/openvla_reference_server.py)
// both take, so that one load client times both.
std::string openvla_body(double keep) {
  json j{{"instruction", "open the drawer carefully"}, {"state", {0.0, 0.5, 0.2, 1.0}}, {"keep_ratio", keep},
         {"return_chunk", true}};
  for (auto [key, seed] : {std::pair<const char*, int>{"full_image", 1}, {"wrist_image", 2}}) {
    cv::Mat m = sieve::server::decode_image(png(seed), 1024, key);
    j[key] = {{"__numpy__", sieve::server::base64_encode(std::string_view(reinterpret_cast<const char*>(m.data), m.total() * 3))},
              {"dtype", "|u1"},
              {"shape", {m.rows, m.cols, 3}}};
  }
  return j.dump();
}

long rss_kb(int pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

json summary(std::vector<double> ms) {
  if (ms.empty()) return json{{"n", 0}};
  std::sort(ms.begin(), ms.end());
  auto q = [&](double p) { return ms[std::min(ms.size() - 1, static_cast<size_t>(p * (ms.size() - 1) + 0.5))]; };
  return json{{"n", ms.size()}, {"p50_ms", q(0.5)}, {"p90_ms", q(0.9)}, {"p99_ms", q(0.99)}, {"max_ms", ms.back()}};
}

}  // namespace

int main(int argc, char** argv) {
  int port = 8080, clients = 16, pid = -1, n = 300, batch = 16;
  double seconds = 10, health = 0.5, keep = 0.5;
  std::string inprocess;
  bool openvla = false;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string k = argv[i], v = argv[i + 1];
    if (k == "--port") port = std::stoi(v);
    else if (k == "--clients") clients = std::stoi(v);
    else if (k == "--seconds") seconds = std::stod(v);
    else if (k == "--health") health = std::stod(v);
    else if (k == "--keep") keep = std::stod(v);
    else if (k == "--pid") pid = std::stoi(v);
    else if (k == "--n") n = std::stoi(v);
    else if (k == "--batch") batch = std::clamp(std::stoi(v), 1, 256);
    else if (k == "--inprocess") inprocess = v;
    else if (k == "--openvla") openvla = v == "1";
    else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  // Bounded: loopback only, at most 256 connections and 300 s.
  clients = std::clamp(clients, 1, 256);
  seconds = std::clamp(seconds, 0.1, 300.0);
  const std::string body = openvla ? openvla_body(keep) : act_body(keep);
  const std::string route = openvla ? "/act" : "/v1/act";

  if (!inprocess.empty()) {
    // Where the time of one act request goes, stage by stage, on this thread (no HTTP):
    // JSON parse alone, full parse (JSON + base64 + PNG decode), validation into an engine
    // input, the forward, and the answer's JSON; the same body with raw pixels instead of
    // PNG; the round trip through the engine's queue and worker; and the forward of a batch
    // of `batch` copies of the same input against B = 1 (the ceiling of batching).
    using namespace sieve::server;
    EngineOptions eo;
    Eigen::setNbThreads(eo.eigen_threads);
    Engine engine(load_model(inprocess), eo);
    sieve::lang::PreferenceParser parser;
    const std::string raw = act_body(keep, true);
    std::map<std::string, std::vector<double>> st;
    auto ms = [](Clock::time_point a, Clock::time_point b) {
      return std::chrono::duration<double, std::milli>(b - a).count();
    };
    InferInput in;
    ActRequest req;
    Resolved res;
    for (int i = 0; i < n + 10; ++i) {
      auto t0 = Clock::now();
      auto parsed = json::parse(body);
      auto t1 = Clock::now();
      req = parse_act_json(body, Limits{});
      auto t2 = Clock::now();
      res = Resolved{};
      in = make_input(req, engine, parser, 0.5, &res);
      auto t3 = Clock::now();
      InferOutput out = engine.run_direct(in);
      auto t4 = Clock::now();
      Timing tm;
      std::string answer = act_response(req, res, out, engine, tm);
      auto t5 = Clock::now();
      ActRequest rr = parse_act_json(raw, Limits{});
      auto t6 = Clock::now();
      if (i < 10 || parsed.empty() || answer.empty() || rr.images.empty()) continue;  // warm-up
      st["json_parse"].push_back(ms(t0, t1));
      st["parse_decode"].push_back(ms(t1, t2));
      st["make_input"].push_back(ms(t2, t3));
      st["forward"].push_back(ms(t3, t4));
      st["respond"].push_back(ms(t4, t5));
      st["parse_decode_raw"].push_back(ms(t5, t6));
      st["decode_and_forward"].push_back(ms(t1, t4));
    }
    json stages = json::object();
    for (auto& [k, v] : st) stages[k] = summary(v);
    // Batch ceiling: the same input B times as one execution, per item against B = 1.
    std::vector<InferInput> many(static_cast<size_t>(std::max(1, batch)), in);
    // Wall clock and process CPU time: on a shared machine a long batched forward is
    // preempted far more often than a short B = 1 one, which biases wall-clock medians
    // against batching; CPU time does not count the time spent waiting for a core.
    auto cpu_ms = [] {
      timespec ts;
      clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
      return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
    };
    std::vector<double> b1, bb, c1, cb;
    const int reps = std::max(20, n / 4);
    for (int i = 0; i < reps + 3; ++i) {
      double u0 = cpu_ms();
      auto t0 = Clock::now();
      engine.run_direct(in);
      auto t1 = Clock::now();
      double u1 = cpu_ms();
      engine.run_direct(many);
      auto t2 = Clock::now();
      double u2 = cpu_ms();
      if (i < 3) continue;
      b1.push_back(ms(t0, t1));
      bb.push_back(ms(t1, t2) / static_cast<double>(many.size()));
      c1.push_back(u1 - u0);
      cb.push_back((u2 - u1) / static_cast<double>(many.size()));
    }
    json bj = {{"batch", many.size()}, {"b1_forward", summary(b1)}, {"per_item_forward", summary(bb)},
               {"b1_cpu", summary(c1)}, {"per_item_cpu", summary(cb)}};
    bj["gain_p50"] = bj["b1_forward"]["p50_ms"].get<double>() / bj["per_item_forward"]["p50_ms"].get<double>();
    bj["cpu_gain_p50"] = bj["b1_cpu"]["p50_ms"].get<double>() / bj["per_item_cpu"]["p50_ms"].get<double>();
    // The queue and worker hand-off: submit + wait against the forward the worker measured.
    engine.start();
    std::vector<double> rt, handoff;
    for (int i = 0; i < n + 10; ++i) {
      auto t0 = Clock::now();
      InferOutput out = engine.submit(in).get();
      double t = ms(t0, Clock::now());
      if (i < 10) continue;
      rt.push_back(t);
      handoff.push_back(t - out.forward_ms);
    }
    engine.stop();
    json j = {{"mode", "inprocess"}, {"keep", keep}, {"k", res.k}, {"forward", stages["forward"]},
              {"decode_and_forward", stages["decode_and_forward"]}, {"stages", stages},
              {"engine_round_trip", summary(rt)}, {"engine_handoff", summary(handoff)},
              {"batching", bj}};
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }

  long rss0 = pid > 0 ? rss_kb(pid) : -1;
  std::mutex mu;
  std::vector<double> act_ms, health_ms;
  std::map<int, long> statuses;
  std::atomic<long> conn_errors{0};
  std::map<std::string, long> error_kinds;  // httplib's reason for each request with no response
  std::vector<double> error_ms;              // and how long each waited before it failed
  auto end = Clock::now() + std::chrono::duration<double>(seconds);
  std::vector<std::thread> ts;
  for (int c = 0; c < clients; ++c)
    ts.emplace_back([&, c] {
      httplib::Client cli("127.0.0.1", port);
      cli.set_keep_alive(true);
      cli.set_tcp_nodelay(true);
      cli.set_read_timeout(30, 0);
      std::mt19937 rng(c + 1);
      std::uniform_real_distribution<double> u(0, 1);
      std::vector<double> a, h;
      std::map<int, long> st;
      while (Clock::now() < end) {
        bool is_health = u(rng) < health;
        auto t0 = Clock::now();
        auto r = is_health ? cli.Get("/v1/health") : cli.Post(route, body, "application/json");
        double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        if (!r) {
          ++conn_errors;
          std::lock_guard<std::mutex> lk(mu);
          ++error_kinds[std::string(is_health ? "health: " : "act: ") + httplib::to_string(r.error())];
          error_ms.push_back(ms);
          continue;
        }
        ++st[r->status];
        (is_health ? h : a).push_back(ms);
      }
      std::lock_guard<std::mutex> lk(mu);
      act_ms.insert(act_ms.end(), a.begin(), a.end());
      health_ms.insert(health_ms.end(), h.begin(), h.end());
      for (auto& [s, k] : st) statuses[s] += k;
    });
  // RSS every 5 s while the load runs: steady memory means a plateau, not a ramp.
  std::vector<long> rss_series;
  if (pid > 0)
    while (Clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::seconds(5));
      rss_series.push_back(rss_kb(pid));
    }
  for (auto& t : ts) t.join();
  long rss1 = pid > 0 ? rss_kb(pid) : -1;
  long fivexx = 0;
  json st = json::object();
  for (auto& [s, k] : statuses) {
    st[std::to_string(s)] = k;
    if (s >= 500) fivexx += k;
  }
  json j = {{"clients", clients}, {"seconds", seconds}, {"health_fraction", health}, {"keep", keep},
            {"act", summary(act_ms)}, {"health", summary(health_ms)},
            {"act_per_second", act_ms.size() / seconds}, {"statuses", st}, {"server_5xx", fivexx},
            {"connection_errors", conn_errors.load()}, {"connection_error_kinds", error_kinds},
            {"connection_error_ms", error_ms}, {"rss_kb_before", rss0}, {"rss_kb_after", rss1},
            {"rss_kb_every_5s", rss_series}};
  std::printf("%s\n", j.dump(2).c_str());
  return fivexx || conn_errors ? 1 : 0;
}
