# Test suite: gtest unit tests per library folder, registered with CTest.
find_package(GTest REQUIRED)
include(GoogleTest)

# The tests' main(), which also serves worker-pool jobs (common/worker_pool.h).
add_library(sieve_test_main STATIC test_main.cc)
target_link_libraries(sieve_test_main PUBLIC sieve_common GTest::gtest)

# sieve_add_test(name src... LIBS lib...): one gtest executable, its tests discovered by CTest.
function(sieve_add_test name)
  cmake_parse_arguments(T "" "" "LIBS;SOURCES" ${ARGN})
  add_executable(${name} ${T_SOURCES} ${T_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE ${T_LIBS} sieve_test_main GTest::gtest)
  target_compile_definitions(${name} PRIVATE SIEVE_SOURCE_DIR="${SIEVE_SOURCE_DIR}"
                                             SIEVE_BINARY_DIR="${CMAKE_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endfunction()

add_subdirectory(common)
add_subdirectory(sim)
add_subdirectory(lang)
add_subdirectory(policy)
add_subdirectory(eval)
add_subdirectory(learn)
add_subdirectory(golden)
add_subdirectory(server)

# The command line as a user drives it. COST: the longest tests start first, so that a fresh
# run (no timings recorded yet) does not end with one of them running alone.
add_test(NAME cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:sieve>)
set_tests_properties(cli_test PROPERTIES ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}" TIMEOUT 300 COST 150)
# docs/cli.md against every subcommand's --help (every flag there, no flag that is not).
add_test(NAME cli_doc COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_doc_test.py $<TARGET_FILE:sieve>
                              ${SIEVE_SOURCE_DIR}/docs/cli.md)
set_tests_properties(cli_doc PROPERTIES TIMEOUT 60)
add_test(NAME mpi_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/mpi/mpi_test.sh $<TARGET_FILE:sieve>)
set_tests_properties(mpi_test PROPERTIES ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}" TIMEOUT 600 COST 300)
# Two ranks on two "hosts": network namespaces joined by a veth pair, TCP between them.
add_test(NAME mpi_two_hosts_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/mpi/two_hosts_test.sh $<TARGET_FILE:sieve>)
set_tests_properties(mpi_two_hosts_test PROPERTIES ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}" TIMEOUT 300
                     SKIP_RETURN_CODE 77)
# The whole learning pipeline at toy size, then resumed.
add_test(NAME reproduce_quick_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/reproduce_quick_test.sh $<TARGET_FILE:sieve>)
set_tests_properties(reproduce_quick_test PROPERTIES ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}" TIMEOUT 1200 COST 1000)
# The dashboard as a person uses it, in headless Chromium.
add_subdirectory(browser)
# The image (Dockerfile) built with podman and serving /v1/ready. Label `container`: several
# minutes of image build, so scripts/test.sh runs it on its own after the rest (ctest -L container).
add_test(NAME container_image_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/container/image_test.sh)
set_tests_properties(container_image_test PROPERTIES LABELS container TIMEOUT 2400 RUN_SERIAL TRUE
                     SKIP_RETURN_CODE 77)
