# sieve_eval: the evaluation protocol the CLI and the server's evaluation jobs share — the
# grid of tasks x perturbations x keep ratios x preferences, the policy's action-chunk
# controller, the worker pool, and the papers' metrics (Wilson intervals, hypervolume,
# expected utility), and remote policies over HTTP (cpp-httplib as a client). Joins sim, lang
# and policy; knows nothing of the learners.
add_library(sieve_eval eval.cc episode_workers.cc metrics.cc grid_spec.cc controller.cc remote_policy.cc)
target_include_directories(sieve_eval PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_eval PUBLIC sieve_common sieve_sim sieve_lang sieve_policy nlohmann_json::nlohmann_json
                      PRIVATE spdlog::spdlog PkgConfig::HTTPLIB)
