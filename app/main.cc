// `sieve`: one program, many subcommands (demos, render, bench, train, eval, serve ...).
#include <omp.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>

#include "app/cli.h"
#include "common/files.h"
#include "common/ranks.h"
#include "common/worker_pool.h"

namespace sieve::app {
std::vector<Registered>& command_registry() {
  static std::vector<Registered> r;
  return r;
}

nlohmann::json load_json_file(const std::string& path, const std::string& what) {
  try {
    return nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw UsageError(what + " '" + path + "' is not valid JSON: " + e.what());
  } catch (const std::runtime_error& e) {
    throw UsageError(e.what());
  }
}

double cpu_seconds() {
  double s = 0;
  for (int who : {RUSAGE_SELF, RUSAGE_CHILDREN}) {
    rusage u{};
    getrusage(who, &u);
    s += u.ru_utime.tv_sec + u.ru_utime.tv_usec * 1e-6 + u.ru_stime.tv_sec + u.ru_stime.tv_usec * 1e-6;
  }
  return s;
}
}  // namespace sieve::app

int main(int argc, char** argv) {
  sieve::serve_if_pool_worker();  // a worker process of this binary never reaches the commands
  using namespace sieve::app;
  CLI::App root{"Sieve: a pruning-aware, preference-conditioned VLA policy — train, serve, evaluate"};
  root.require_subcommand(1);
  bool verbose = false;
  root.add_flag("-v,--verbose", verbose, "debug logging");
  auto& reg = command_registry();
  std::sort(reg.begin(), reg.end(), [](auto& a, auto& b) { return a.name < b.name; });
  std::map<std::string, CommandFn> runs;
  // A name "parent child" registers a nested subcommand under `parent` (created if needed).
  for (auto& r : reg) {
    auto sp = r.name.find(' ');
    if (sp == std::string::npos) {
      runs[r.name] = r.fn(root);
      continue;
    }
    std::string parent = r.name.substr(0, sp);
    CLI::App* p = nullptr;
    try {
      p = root.get_subcommand(parent);
    } catch (const CLI::OptionNotFound&) {
      p = root.add_subcommand(parent, parent + " commands");
      p->require_subcommand(1);
    }
    runs[r.name] = r.fn(*p);
  }
  try {
    root.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return root.exit(e);
  }
  spdlog::set_level(verbose ? spdlog::level::debug : spdlog::level::info);
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  for (auto* sub : root.get_subcommands()) {
    auto it = runs.end();
    for (auto* child : sub->get_subcommands()) {
      auto nested = runs.find(sub->get_name() + " " + child->get_name());
      if (nested != runs.end()) it = nested;
    }
    if (it == runs.end()) it = runs.find(sub->get_name());
    if (it == runs.end()) continue;
    // Under mpirun this process is one rank of the run (common/ranks.h). An error on one rank
    // ends every rank with its message, so none is left waiting for it.
    sieve::ranks::init(argc, argv);
    auto fail = [&](const std::string& msg, int rc) {
      if (sieve::ranks::size() > 1) sieve::ranks::abort_all("sieve " + sub->get_name() + ": " + msg);
      std::fprintf(stderr, "sieve %s: %s\n", sub->get_name().c_str(), msg.c_str());
      return rc;
    };
    // A command that does not deal its work to ranks would run N times over and write the
    // same files at once.
    static const char* const kRankAware[] = {"eval", "demos", "train bc", "train grpo", "train morl"};
    if (sieve::ranks::size() > 1 &&
        std::none_of(std::begin(kRankAware), std::end(kRankAware), [&](const char* c) { return it->first == c; }))
      return fail("runs on one process only; under mpirun only `sieve eval`, `sieve demos`, `sieve train bc`, "
                  "`sieve train grpo` and `sieve train morl` deal their work to ranks (`sieve reproduce --launch "
                  "'mpirun ...'` runs each of its steps that way)", 2);
    // Ranks on one host share its cores: each takes its share of OpenMP threads (the batch
    // loops and GEMMs) unless OMP_NUM_THREADS says otherwise.
    if (sieve::ranks::size() > 1 && !std::getenv("OMP_NUM_THREADS")) {
      const char* local = std::getenv("OMPI_COMM_WORLD_LOCAL_SIZE");
      const int on_host = local ? std::max(1, std::atoi(local)) : 1;
      omp_set_num_threads(std::max(1, omp_get_num_procs() / on_host));
    }
    try {
      const int rc = it->second();
      sieve::ranks::finalize();
      return rc;
    } catch (const UsageError& e) {
      return fail(e.what(), 2);
    } catch (const std::exception& e) {
      return fail(std::string("error: ") + e.what(), 1);
    }
  }
  return 1;
}
