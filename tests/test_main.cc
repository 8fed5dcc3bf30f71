// The test programs' main(): a test program is also the binary its worker processes run
// (common/worker_pool.h), so it serves a pool worker's jobs when started as one.
#include <gtest/gtest.h>

#include "common/worker_pool.h"

int main(int argc, char** argv) {
  sieve::serve_if_pool_worker();
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
