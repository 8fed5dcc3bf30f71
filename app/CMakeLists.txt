# The `sieve` command line program. Every app/cmd_*.cc registers one subcommand through
# CommandRegistry (see cli.h); a new subcommand is a new file listed here.
add_executable(sieve
  main.cc
  cmd_sim.cc
  cmd_bench_sim.cc
  cmd_bench.cc
  cmd_bench_eval.cc
  cmd_trace.cc
  cmd_train.cc
  cmd_eval.cc
  cmd_front.cc
  cmd_plot.cc
  cmd_reproduce.cc
  cmd_serve.cc
  cmd_weights.cc)
set_target_properties(sieve PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(sieve PRIVATE sieve_server sieve_learn sieve_eval sieve_image sieve_policy sieve_lang sieve_sim
                                    sieve_common CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json
                                    ${OpenCV_LIBS})
