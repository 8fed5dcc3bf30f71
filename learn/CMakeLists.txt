# sieve_learn: the learners — behaviour cloning (with DAgger rounds), pruning-aware GRPO,
# multi-objective stage II — their datasets, configs and run folders, and the report of the
# reproduction pipeline. Runs its policies through sieve_eval.
add_library(sieve_learn
  config.cc
  dataset.cc
  data_parallel.cc
  run_state.cc
  bc.cc
  dagger.cc
  grpo.cc
  linear_support.cc
  morl.cc
  report.cc)
target_include_directories(sieve_learn PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_learn PUBLIC sieve_eval sieve_policy sieve_sim sieve_lang sieve_common
                                         nlohmann_json::nlohmann_json
                      PRIVATE spdlog::spdlog)
