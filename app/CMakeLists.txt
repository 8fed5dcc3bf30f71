# The `sieve` command line program. Every app/cmd_*.cc registers one subcommand through
# CommandRegistry (see cli.h), so subcommands are added by adding a file.
file(GLOB SIEVE_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
# Commands of a layer that is left out of the build are left out too.
foreach(pair "cmd_bench.cc:sieve_policy" "cmd_train.cc:sieve_learn" "cmd_eval.cc:sieve_learn" "cmd_eval.cc:sieve_lang" "cmd_plot.cc:sieve_learn" "cmd_front.cc:sieve_learn" "cmd_serve.cc:sieve_server")
  string(REPLACE ":" ";" kv ${pair})
  list(GET kv 0 file)
  list(GET kv 1 lib)
  if(NOT TARGET ${lib})
    list(REMOVE_ITEM SIEVE_APP_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/${file})
  endif()
endforeach()
add_executable(sieve ${SIEVE_APP_SOURCES})
set_target_properties(sieve PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(sieve PRIVATE sieve_common sieve_sim CLI11::CLI11 spdlog::spdlog
                      nlohmann_json::nlohmann_json ${OpenCV_LIBS})
foreach(lib sieve_lang sieve_policy sieve_learn sieve_server)
  if(TARGET ${lib})
    target_link_libraries(sieve PRIVATE ${lib})
    string(TOUPPER ${lib} upper)
    target_compile_definitions(sieve PRIVATE HAVE_${upper}=1)
  endif()
endforeach()
