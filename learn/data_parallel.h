// A training step's batch dealt to OpenMPI ranks by parts: the batch splits into parts as
// Policy::forward splits it (Activations::batch_parts), part p runs forward and backward on
// rank p % ranks, and the parts' gradients are all-gathered and summed in part order, so every
// rank ends with the bits one process computes with the same number of parts.
#pragma once
#include <utility>
#include <vector>

#include "policy/policy.h"

namespace sieve::learn {

// The [begin, end) rows of each part of a batch of B split into `parts` (at most B), as
// Policy::forward splits it.
std::vector<std::pair<int, int>> batch_part_ranges(int B, int parts);

// Under mpirun: `mine` holds this rank's parts' gradients (each pol.params().size() floats, in
// part order); leaves in pol's gradient the sum of every part's, part 0 first, then 1, ... —
// one all-gather. Adds the time spent in it to *seconds (if given).
void sum_part_grads(policy::Policy& pol, int parts, const std::vector<float>& mine, double* seconds = nullptr);

}  // namespace sieve::learn
