// Subcommand registry for the `sieve` program. Each app/cmd_*.cc defines one static
// CommandRegistrar that adds its subcommand to the CLI11 app; main() runs the chosen one.
#pragma once
#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <memory>
#include <string>
#include <vector>

namespace sieve::app {

// A subcommand's entry point: returns the process exit code.
using CommandFn = std::function<int()>;

// Called once at start-up with the root app; adds a subcommand and returns the function
// that runs it (options bound to variables the closure owns).
using RegisterFn = std::function<CommandFn(CLI::App& root)>;

struct Registered {
  std::string name;
  RegisterFn fn;
};

std::vector<Registered>& command_registry();

struct CommandRegistrar {
  CommandRegistrar(std::string name, RegisterFn fn) {
    command_registry().push_back({std::move(name), std::move(fn)});
  }
};

// Thrown by commands for bad user input: main prints the message and exits with code 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// For unsigned options such as --seed, which CLI11 would read "-1" into as 2^64 - 1.
inline const CLI::Validator kNonNegativeInteger(
    [](std::string& v) {
      bool ok = !v.empty() && v.size() <= 20 && v.find_first_not_of("0123456789") == std::string::npos;
      return ok ? std::string() : "must be a non-negative integer, got " + v;
    },
    "integer >= 0");

// A JSON file the user named (`what` names it in messages): a missing file or bad JSON is a
// UsageError.
nlohmann::json load_json_file(const std::string& path, const std::string& what);

// CPU seconds (user + system) of this process and of its children that have been reaped
// (benchmarks: a worker pool's processes are reaped when its run ends).
double cpu_seconds();

}  // namespace sieve::app
