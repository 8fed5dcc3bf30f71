// The ranks of one run launched on several processes or machines by OpenMPI's `mpirun`: the
// second launcher of Sieve's episode loops (the first is a worker pool, common/worker_pool.h).
// Work is dealt to ranks by index (item i runs on rank i % size), each rank may run its share
// on a worker pool of its own, and rank 0 gathers the results in a fixed order, so a run gives
// the same bytes on any number of ranks. Without mpirun (no OMPI_COMM_WORLD_SIZE in the
// environment) there is one rank, MPI is never initialised, and every call below is a no-op.
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace sieve {
class BinaryReader;
class BinaryWriter;
}  // namespace sieve

namespace sieve::ranks {

// In main(), after serve_if_pool_worker(): joins the MPI run when launched by mpirun. Checks
// that every rank runs the same binary with the same arguments (else every rank stops with a
// message naming the first that differs).
void init(int argc, char** argv);
// Leaves the MPI run (at a normal exit).
void finalize();

int rank();
int size();
inline bool root() { return rank() == 0; }
// Whether item i of a dealt list is this rank's.
inline bool mine(size_t i) { return static_cast<int>(i % static_cast<size_t>(size())) == rank(); }
// How many of items 0..n-1 are this rank's.
inline size_t share(size_t n) {
  return (n + static_cast<size_t>(size()) - 1 - static_cast<size_t>(rank())) / static_cast<size_t>(size());
}

// Every rank's bytes, in rank order, at every rank (an all-gather of variable size).
std::vector<std::string> all_gather(const std::string& mine);
// The items of a dealt list (0..count-1) that every rank ran, at every rank: put(w, i) writes
// this rank's item i (for each i of `local`), get(r, i) reads another rank's item i in place.
// `what` names the items in messages ("rollouts"). Returns the bytes this rank received.
size_t share_dealt(const std::vector<size_t>& local, size_t count, const std::function<void(BinaryWriter&, size_t)>& put,
                 const std::function<void(BinaryReader&, size_t)>& get, const std::string& what);
// Rank 0 gets every rank's bytes, in rank order (a gather of variable size); the other ranks
// get an empty list. For results only rank 0 writes (demonstrations), so that no rank holds
// the whole run's output but the one that writes it.
std::vector<std::string> gather_to_root(const std::string& mine);
// Ends every rank with a message if `value` (e.g. a hash of the weights) is not the same on
// every rank: ranks that drifted apart stop at once instead of writing a mixed run.
void same_everywhere(uint64_t value, const std::string& what);

// Ends every rank of the run with `why` (from any rank, e.g. after an error it cannot share).
[[noreturn]] void abort_all(const std::string& why);

}  // namespace sieve::ranks
