// The remote-policy client's pure parts: policy URLs (what is shown, what is refused), header
// lines, action maps, and the server's host allowlist. The HTTP behaviour (timeouts, retries,
// both protocols against a real server) is tests/server/remote_policy_test.py.
#include "eval/remote_policy.h"

#include <gtest/gtest.h>

#include "server/server.h"

namespace sieve::eval {
namespace {

TEST(RemotePolicy, ParsesUrls) {
  auto u = parse_policy_url("http://Policy.Lab:8000/vla/?token=abc");
  EXPECT_EQ(u.scheme, "http");
  EXPECT_EQ(u.host, "policy.lab");
  EXPECT_EQ(u.port, 8000);
  EXPECT_EQ(u.path, "/vla");
  EXPECT_EQ(u.query, "token=abc");
  EXPECT_EQ(parse_policy_url("https://h").port, 443);
  EXPECT_EQ(parse_policy_url("http://h").port, 80);
  auto v6 = parse_policy_url("http://[::1]:9000");
  EXPECT_EQ(v6.host, "::1");
  EXPECT_EQ(v6.port, 9000);
  for (const char* bad : {"ftp://h", "file:///etc/passwd", "h:8000", "http://", "http://h:0", "http://h:99999",
                          "http://user:pw@h", "http://h/x#frag", "http://h a", "http://h:80x"})
    EXPECT_THROW(parse_policy_url(bad), std::invalid_argument) << bad;
}

TEST(RemotePolicy, ShownUrlHasNoQueryOrUserInfo) {
  EXPECT_EQ(public_url("http://h:1/p?token=secret"), "http://h:1/p");
  EXPECT_EQ(public_url("http://u:pw@h:1/p"), "http://h:1/p");
  EXPECT_EQ(public_url("http://h:1/p#x"), "http://h:1/p");
  RemotePolicy p;
  p.url = "http://h:1/?k=secret";
  p.headers = {{"Authorization", "Bearer secret"}};
  const std::string shown = describe_remote(p).dump();
  EXPECT_EQ(shown.find("secret"), std::string::npos) << shown;
  EXPECT_NE(shown.find("Authorization"), std::string::npos) << shown;
}

TEST(RemotePolicy, HeaderLines) {
  EXPECT_EQ(parse_header_line("Authorization:  Bearer x "), (std::pair<std::string, std::string>{"Authorization", "Bearer x"}));
  for (const char* bad : {"NoColon", ": v", "Bad Name: v", "Host: h", "content-length: 3", "X: a\r\nInjected: 1"})
    EXPECT_THROW(parse_header_line(bad), std::invalid_argument) << bad;
}

TEST(RemotePolicy, MapsActions) {
  EXPECT_EQ(map_action({0.1f, 0.2f, 0.3f, -1.f}, ActionMap::kAuto), (std::array<float, 4>{0.1f, 0.2f, 0.3f, -1.f}));
  // OpenVLA's 7-D: rotation dropped, grip in [0, 1] with 1 open -> +1 open.
  EXPECT_EQ(map_action({0.1f, 0.2f, 0.3f, 9.f, 9.f, 9.f, 1.f}, ActionMap::kAuto), (std::array<float, 4>{0.1f, 0.2f, 0.3f, 1.f}));
  EXPECT_EQ(map_action({0, 0, 0, 0, 0, 0, 0.f}, ActionMap::kXyzRpyGrip01)[3], -1.f);
  EXPECT_EQ(map_action({0, 0, 0, 0, 0, 0, 1.f}, ActionMap::kXyzRpyCloseGrip)[3], -1.f);
  EXPECT_EQ(map_action({0, 0, 0, 0, 0, 0, -0.5f}, ActionMap::kXyzRpyGrip)[3], -0.5f);
  EXPECT_THROW(map_action({0, 0, 0}, ActionMap::kAuto), std::invalid_argument);
  EXPECT_THROW(map_action({0, 0, 0, 0}, ActionMap::kXyzRpyGrip), std::invalid_argument);
  EXPECT_THROW(map_action({0, 0, 0, NAN}, ActionMap::kSieve), std::invalid_argument);
  for (const char* m : {"auto", "sieve", "xyz-rpy-grip", "xyz-rpy-grip01", "xyz-rpy-closegrip"})
    EXPECT_EQ(action_map_name(parse_action_map(m)), m);
  EXPECT_THROW(parse_action_map("rpy"), std::invalid_argument);
}

TEST(RemotePolicy, ServerAllowlist) {
  using server::policy_host_allowed;
  EXPECT_FALSE(policy_host_allowed("http://127.0.0.1:8000", {}));
  EXPECT_TRUE(policy_host_allowed("http://127.0.0.1:8000", {"127.0.0.1"}));
  EXPECT_TRUE(policy_host_allowed("http://Policy.Lab:8000", {"policy.lab:8000"}));
  EXPECT_FALSE(policy_host_allowed("http://policy.lab:8001", {"policy.lab:8000"}));
  EXPECT_FALSE(policy_host_allowed("http://localhost:8000", {"127.0.0.1"}));  // names are not resolved
  EXPECT_FALSE(policy_host_allowed("http://127.0.0.1.evil.example:80", {"127.0.0.1"}));
  EXPECT_TRUE(policy_host_allowed("http://[::1]:9000", {"[::1]:9000"}));
  EXPECT_TRUE(policy_host_allowed("http://[::1]:9000", {"::1"}));
  EXPECT_FALSE(policy_host_allowed("file:///etc/passwd", {"127.0.0.1"}));
}

}  // namespace
}  // namespace sieve::eval
