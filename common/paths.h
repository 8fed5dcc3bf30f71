// Locating Sieve's data (scenes, dashboard, default model) at run time.
#pragma once
#include <string>

namespace sieve {

// The folder that holds sim/, dashboard/, models/: $SIEVE_HOME if set, else the source tree
// the binary was built from. Thread-safe.
std::string sieve_home();

// sieve_home() + "/" + rel.
std::string sieve_path(const std::string& rel);

}  // namespace sieve
