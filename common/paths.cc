// Finding Sieve's data (scenes, dashboard, models) from SIEVE_HOME or the build tree. See paths.h.
#include "common/paths.h"

#include <cstdlib>

namespace sieve {

std::string sieve_home() {
  const char* env = std::getenv("SIEVE_HOME");
  if (env && *env) return env;
  return SIEVE_SOURCE_DIR;
}

std::string sieve_path(const std::string& rel) { return sieve_home() + "/" + rel; }

}  // namespace sieve
