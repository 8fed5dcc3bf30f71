# sieve_policy: the vision-language-action policy (patch tokens, PARL-VLA pruner, pre-norm
# transformer, MO-VLA FiLM head), its critics, optimiser and checkpoints. Eigen only (plus
# sieve_common for checksummed files); OpenMP spreads batches and GEMMs over the cores.
find_package(OpenMP REQUIRED COMPONENTS CXX)
add_library(sieve_policy
  tokenizer.cc
  policy.cc
  critic.cc
  optim.cc
  checkpoint.cc
  bench.cc)
target_include_directories(sieve_policy PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_policy PUBLIC Eigen3::Eigen sieve_common OpenMP::OpenMP_CXX)
# GCC 12 flags AVX-512 intrinsics inside Eigen as maybe-uninitialized: a known false positive.
target_compile_options(sieve_policy PUBLIC -Wno-maybe-uninitialized)
