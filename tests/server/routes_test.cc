// The route handlers without a socket: each runs on a plain httplib::Request and Response,
// the table names every route once, and the error wrapper answers a client's mistakes with
// their 4xx and the server's own exceptions with a 500 that carries a request id.
#include <gtest/gtest.h>

#include <atomic>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>

#include "server/api_error.h"
#include "server/engine.h"
#include "server/http.h"
#include "server/metrics.h"
#include "server/routes.h"
#include "tests/server/fixtures.h"

#include <httplib.h>

using namespace sieve::server;
using nlohmann::json;

namespace {

// The status of the ApiError f throws (0 if it throws none).
template <class F>
int api_status(F f) {
  try {
    f();
  } catch (const ApiError& e) {
    return e.status;
  }
  return 0;
}

struct RoutesFixture : ::testing::Test {
  ServerOptions opt;
  Metrics metrics;
  std::atomic<bool> draining{false};
  Routes routes{opt, metrics, draining};
};

TEST(RouteTable, EveryMethodAndPathOnceWithAHandler) {
  std::set<std::pair<std::string, std::string>> seen;
  for (const auto& r : Routes::table()) {
    EXPECT_TRUE(seen.insert({r.method, r.path}).second) << r.method << " " << r.path;
    EXPECT_NE(r.fn, nullptr) << r.path;
  }
  EXPECT_TRUE(seen.count({"GET", "/v1/model"}));
  EXPECT_TRUE(seen.count({"POST", "/act"}));
}

TEST_F(RoutesFixture, HealthAnswersBeforeTheModelAndReadinessWaitsForIt) {
  httplib::Request req;
  httplib::Response res;
  routes.get_health(req, res);
  EXPECT_EQ(json::parse(res.body)["status"], "ok");
  EXPECT_EQ(api_status([&] { routes.get_ready(req, res); }), 503);
  EXPECT_EQ(api_status([&] { routes.get_model(req, res); }), 503);
  routes.attach(small_engine());
  httplib::Response ready, model;
  routes.get_ready(req, ready);
  EXPECT_EQ(json::parse(ready.body)["status"], "ready");
  routes.get_model(req, model);
  auto m = json::parse(model.body);
  EXPECT_EQ(m["action"]["dim"], 4);
  EXPECT_EQ(m["tokens"]["default_keep_ratio"], opt.default_keep_ratio);
  draining = true;
  EXPECT_EQ(api_status([&] { routes.get_ready(req, ready); }), 503);
}

TEST_F(RoutesFixture, ARequestsOwnBadValuesAreItsErrors) {
  routes.attach(small_engine());
  httplib::Request req;
  httplib::Response res;
  req.set_header("Content-Type", "application/json");
  req.body = R"({"instruction": 5, "images": {}})";  // a number where a string belongs
  EXPECT_EQ(api_status([&] { routes.post_act(req, res); }), 400);
  req.body = R"({"suite": "mw8", "episodes": "many"})";
  EXPECT_EQ(api_status([&] { routes.post_evaluations(req, res); }), 400);
  req.headers.clear();  // set_header adds a second value; the first would still be read
  req.set_header("Content-Type", "text/plain");
  EXPECT_EQ(api_status([&] { routes.post_evaluations(req, res); }), 415);
  httplib::Request job;
  job.path = "/v1/evaluations/e-none";
  EXPECT_EQ(api_status([&] { routes.get_evaluation(job, res); }), 404);
}

TEST_F(RoutesFixture, TasksListEverySuite) {
  httplib::Request req;
  httplib::Response res;
  routes.get_tasks(req, res);
  auto j = json::parse(res.body);
  EXPECT_EQ(j["suites"]["mw8"].size(), 8u);
  EXPECT_EQ(j["tasks"].size(), 14u);
}

// What the dispatcher does with an exception: ApiError keeps its status, type and
// Retry-After; any other exception — invalid_argument and JSON errors included — is the
// server's, a 500 whose body names a request id and not the exception's text.
TEST(ErrorShape, ServerExceptionsAre500sWithARequestId) {
  httplib::Request req;
  req.method = "GET";
  auto answer = [&](std::exception_ptr e) {
    httplib::Response res;
    send_exception(req, res, "/v1/x", e);
    return res;
  };
  auto api = answer(std::make_exception_ptr(api_error(429, "full", 3)));
  EXPECT_EQ(api.status, 429);
  EXPECT_EQ(json::parse(api.body)["error"]["type"], "queue_full_error");
  EXPECT_EQ(api.get_header_value("Retry-After"), "3");
  for (auto e : {std::make_exception_ptr(std::invalid_argument("shape mismatch in a layer")),
                 std::make_exception_ptr(std::runtime_error("disk full")), std::make_exception_ptr(42)}) {
    auto res = answer(e);
    EXPECT_EQ(res.status, 500);
    auto body = json::parse(res.body);
    EXPECT_EQ(body["error"]["type"], "server_error");
    const std::string id = body["error"]["request_id"];
    EXPECT_FALSE(id.empty());
    EXPECT_EQ(res.get_header_value("X-Request-Id"), id);
    EXPECT_EQ(body["error"]["message"].get<std::string>().find("shape mismatch"), std::string::npos);
  }
  try {
    (void)json::parse("{").at("x");
  } catch (...) {
    EXPECT_EQ(answer(std::current_exception()).status, 500);
  }
  req.set_header("X-Request-Id", "client-7");
  auto mine = answer(std::make_exception_ptr(std::runtime_error("x")));
  EXPECT_EQ(json::parse(mine.body)["error"]["request_id"], "client-7");
}

}  // namespace
