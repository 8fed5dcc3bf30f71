// The server's options and the checks made on them; see options.h.
#include "server/options.h"

#include <cctype>
#include <stdexcept>

#include "common/files.h"
#include "eval/remote_policy.h"

namespace sieve::server {

std::vector<std::string> read_api_keys(const std::string& path) {
  std::string text = read_file(path);
  std::vector<std::string> keys;
  size_t i = 0;
  while (i <= text.size()) {
    size_t j = text.find('\n', i);
    if (j == std::string::npos) j = text.size();
    std::string line = text.substr(i, j - i);
    size_t a = line.find_first_not_of(" \t\r");
    size_t b = line.find_last_not_of(" \t\r");
    if (a != std::string::npos && line[a] != '#') keys.push_back(line.substr(a, b - a + 1));
    i = j + 1;
  }
  if (keys.empty()) throw std::runtime_error(path + ": no API key in the file");
  return keys;
}

bool policy_host_allowed(const std::string& url, const std::vector<std::string>& allowed) {
  eval::PolicyUrl u;
  try {
    u = eval::parse_policy_url(url);
  } catch (const std::invalid_argument&) {
    return false;
  }
  const std::string with_port = (u.host.find(':') != std::string::npos ? "[" + u.host + "]" : u.host) + ":" +
                                std::to_string(u.port);
  for (std::string a : allowed) {
    for (auto& c : a) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (a.size() > 2 && a.front() == '[' && a.back() == ']') a = a.substr(1, a.size() - 2);
    if (a == u.host || a == with_port) return true;
  }
  return false;
}

}  // namespace sieve::server
