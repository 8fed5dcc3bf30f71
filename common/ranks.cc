// Ranks of an OpenMPI run. See ranks.h.
#include "common/ranks.h"

#define OMPI_SKIP_MPICXX 1  // the C API only
#include <mpi.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include "common/binio.h"
#include "common/files.h"

namespace sieve::ranks {

namespace {
int g_rank = 0, g_size = 1;
bool g_mpi = false;

void check(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char msg[MPI_MAX_ERROR_STRING];
  int n = 0;
  MPI_Error_string(rc, msg, &n);
  throw std::runtime_error(std::string(what) + ": " + std::string(msg, static_cast<size_t>(n)));
}

// What must be the same on every rank: the binary's bytes and the command line.
std::string launch_fingerprint(int argc, char** argv) {
  std::string exe;
  try {
    exe = read_file("/proc/self/exe");
  } catch (const std::exception&) {
  }
  std::string args;
  for (int i = 1; i < argc; ++i) (args += argv[i]) += '\0';
  char buf[40];
  std::snprintf(buf, sizeof buf, "%08x %08x", crc32_of(exe.data(), exe.size()), crc32_of(args.data(), args.size()));
  return buf;
}
// Each rank's offset in a gather of `lens` bytes per rank; returns the total.
long long offsets(const std::vector<int>& lens, std::vector<int>& offs) {
  offs.assign(lens.size(), 0);
  long long total = 0;
  for (size_t r = 0; r < lens.size(); ++r) {
    offs[r] = static_cast<int>(std::min<long long>(total, INT32_MAX));
    total += lens[r];
  }
  return total;
}
}  // namespace

void init(int argc, char** argv) {
  const char* world = std::getenv("OMPI_COMM_WORLD_SIZE");
  if (!world) return;
  int provided = 0;
  check(MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  g_mpi = true;
  // Errors come back as codes (and become exceptions) instead of aborting inside MPI.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  check(MPI_Comm_rank(MPI_COMM_WORLD, &g_rank), "MPI_Comm_rank");
  check(MPI_Comm_size(MPI_COMM_WORLD, &g_size), "MPI_Comm_size");
  const std::string fp = launch_fingerprint(argc, argv);
  const auto all = all_gather(fp);
  for (int r = 1; r < g_size; ++r)
    if (all[static_cast<size_t>(r)] != all[0]) {
      if (g_rank == 0)
        std::fprintf(stderr,
                     "sieve: rank %d runs another binary or other arguments than rank 0 (binary and "
                     "arguments %s against %s): every rank must run the same command\n",
                     r, all[static_cast<size_t>(r)].c_str(), all[0].c_str());
      MPI_Finalize();
      std::exit(2);
    }
}

void finalize() {
  if (g_mpi) MPI_Finalize();
  g_mpi = false;
}

int rank() { return g_rank; }
int size() { return g_size; }

namespace {
// Every rank's bytes, in rank order, at every rank (to_root: at rank 0 only; the others get
// an empty list).
std::vector<std::string> gather(const std::string& mine, bool to_root) {
  if (!g_mpi || g_size == 1) return {mine};
  const long long n = static_cast<long long>(mine.size());
  if (n > INT32_MAX) throw std::runtime_error("ranks: more than 2 GiB from one rank");
  const int len = static_cast<int>(n);
  std::vector<int> lens(static_cast<size_t>(g_size)), offs;
  check(to_root ? MPI_Gather(&len, 1, MPI_INT, lens.data(), 1, MPI_INT, 0, MPI_COMM_WORLD)
                : MPI_Allgather(&len, 1, MPI_INT, lens.data(), 1, MPI_INT, MPI_COMM_WORLD),
        "gathering the sizes");
  const bool here = !to_root || g_rank == 0;
  const long long total = offsets(lens, offs);
  if (here && total > INT32_MAX) {
    if (to_root) abort_all("ranks: more than 2 GiB gathered at rank 0");
    throw std::runtime_error("ranks: more than 2 GiB gathered");
  }
  std::string buf(here ? static_cast<size_t>(total) : 0, '\0');
  check(to_root ? MPI_Gatherv(mine.data(), len, MPI_BYTE, buf.data(), lens.data(), offs.data(), MPI_BYTE, 0, MPI_COMM_WORLD)
                : MPI_Allgatherv(mine.data(), len, MPI_BYTE, buf.data(), lens.data(), offs.data(), MPI_BYTE, MPI_COMM_WORLD),
        "gathering the bytes");
  std::vector<std::string> out;
  if (!here) return out;
  for (size_t r = 0; r < lens.size(); ++r) out.push_back(buf.substr(static_cast<size_t>(offs[r]), static_cast<size_t>(lens[r])));
  return out;
}
}  // namespace

std::vector<std::string> all_gather(const std::string& mine) { return gather(mine, false); }
std::vector<std::string> gather_to_root(const std::string& mine) { return gather(mine, true); }

void same_everywhere(uint64_t value, const std::string& what) {
  if (!g_mpi || g_size == 1) return;
  std::vector<uint64_t> all(static_cast<size_t>(g_size));
  check(MPI_Allgather(&value, 1, MPI_UINT64_T, all.data(), 1, MPI_UINT64_T, MPI_COMM_WORLD), "MPI_Allgather");
  for (int r = 1; r < g_size; ++r)
    if (all[static_cast<size_t>(r)] != all[0])
      abort_all(what + " differ between rank 0 and rank " + std::to_string(r) + ": the ranks drifted apart");
}

size_t share_dealt(const std::vector<size_t>& local, size_t count, const std::function<void(BinaryWriter&, size_t)>& put,
                   const std::function<void(BinaryReader&, size_t)>& get, const std::string& what) {
  static constexpr char kMagic[9] = "SIEVERNK";
  BinaryWriter w(kMagic, 1);
  w.put<uint64_t>(local.size());
  for (size_t i : local) {
    w.put<uint64_t>(i);
    put(w, i);
  }
  const auto parts = all_gather(w.finish());
  size_t received = 0;
  for (size_t k = 0; k < parts.size(); ++k) {
    if (static_cast<int>(k) == g_rank) continue;
    received += parts[k].size();
    BinaryReader r(parts[k], kMagic, 1, "rank " + std::to_string(k) + "'s " + what);
    const uint64_t n = r.get<uint64_t>();
    for (uint64_t j = 0; j < n; ++j) {
      const uint64_t i = r.get<uint64_t>();
      if (i >= count) r.fail("an index out of range");
      get(r, i);
    }
    if (!r.at_end()) r.fail("trailing bytes");
  }
  return received;
}

void abort_all(const std::string& why) {
  std::fprintf(stderr, "sieve: rank %d of %d: %s\n", g_rank, g_size, why.c_str());
  std::fflush(stderr);
  if (g_mpi) MPI_Abort(MPI_COMM_WORLD, 1);
  std::exit(1);
}

}  // namespace sieve::ranks
