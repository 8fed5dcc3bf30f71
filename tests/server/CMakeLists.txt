# Server tests: unit (codecs, parsing, engine, metrics), in-process HTTP (a Server on a free
# port + httplib client), and contract tests that start the built `sieve serve` binary.
sieve_add_test(server_unit_test server_unit_test.cc routes_test.cc LIBS sieve_server)
sieve_add_test(server_http_test http_test.cc LIBS sieve_server sieve_policy)
# Evaluation jobs: the SQLite job store, grid parsing, CSV, WebM videos, the runner.
find_package(SQLite3 REQUIRED)
sieve_add_test(server_jobs_test job_store_test.cc job_store_lease_test.cc eval_jobs_test.cc
               LIBS sieve_server SQLite::SQLite3)

# Contract: OpenAPI lint + every response validated against api/openapi.yaml (node + ajv).
# Skips (77) when node or tests/server/contract/node_modules is missing: `npm ci` there.
# (29 s on an idle machine; it timed out at 120 s once while other jobs shared the cores.)
find_program(NODE_EXECUTABLE node)
if(NODE_EXECUTABLE)
  add_test(NAME server_contract
           COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/contract/contract_test.mjs
                   $<TARGET_FILE:sieve> ${SIEVE_SOURCE_DIR}/api/openapi.yaml)
  set_tests_properties(server_contract PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
                       ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endif()
# The curl examples of clients/ and the Python client against the built binary.
add_test(NAME server_clients COMMAND bash ${SIEVE_SOURCE_DIR}/clients/test_clients.sh $<TARGET_FILE:sieve>)
set_tests_properties(server_clients PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120
                     ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")

# server/README.md's option table matches `sieve serve --help` (every option, every default).
add_test(NAME server_options_doc
         COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/serve_options_doc_test.py $<TARGET_FILE:sieve>
                 ${SIEVE_SOURCE_DIR}/server/README.md)

# sieve_load: the bounded loopback load generator / latency benchmark (a program, not a test);
# tests/server/bench_server.sh runs the figures of the README with it.
add_executable(sieve_load load_client.cc)
target_link_libraries(sieve_load PRIVATE sieve_server)

# Evaluation jobs survive SIGKILL: kill the server mid-job, restart it on the same data
# directory, check that the job finishes with every episode of the grid exactly once.
find_program(PYTHON3_EXECUTABLE python3)
if(PYTHON3_EXECUTABLE)
  add_test(NAME server_eval_resume
           COMMAND ${PYTHON3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/eval_resume_test.py $<TARGET_FILE:sieve>)
  set_tests_properties(server_eval_resume PROPERTIES TIMEOUT 900 ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endif()

# The shared PostgreSQL job store: the lease checks of job_store_lease_test.cc against a
# throw-away cluster (with_postgres.py), and two replicas behind one database with one of them
# SIGKILLed mid-job (replicas_test.py).
if(PYTHON3_EXECUTABLE)
  add_test(NAME server_job_store_postgres
           COMMAND ${PYTHON3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/with_postgres.py
                   $<TARGET_FILE:server_jobs_test> --gtest_filter=Stores/Leases.*/postgres)
  set_tests_properties(server_job_store_postgres PROPERTIES TIMEOUT 120)
  add_test(NAME server_replicas
           COMMAND ${PYTHON3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/replicas_test.py $<TARGET_FILE:sieve>)
  set_tests_properties(server_replicas PROPERTIES TIMEOUT 400 ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endif()

# libFuzzer target over request parsing and image decoding (clang only):
#   CC=clang CXX=clang++ cmake -DSIEVE_FUZZ=ON ...; build sieve_fuzz_request
if(SIEVE_FUZZ)
  add_executable(sieve_fuzz_request fuzz_request.cc)
  target_link_libraries(sieve_fuzz_request PRIVATE sieve_server)
  target_compile_options(sieve_fuzz_request PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(sieve_fuzz_request PRIVATE -fsanitize=fuzzer,address,undefined)
endif()

# Remote policies (eval/remote_policy.h): sieve eval and evaluation jobs against a loopback
# Sieve server (both protocols equal the local run) and against misbehaving remotes; the
# allowlist; credentials never shown.
if(PYTHON3_EXECUTABLE)
  add_test(NAME server_remote_policy
           COMMAND ${PYTHON3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/remote_policy_test.py $<TARGET_FILE:sieve>)
  set_tests_properties(server_remote_policy PROPERTIES TIMEOUT 600 ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endif()
