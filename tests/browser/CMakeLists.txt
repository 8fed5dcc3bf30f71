# The dashboard in headless Chromium (playwright-core drives Debian's chromium): starts the
# built `sieve serve`, submits a grid through the form and checks tables, plots, videos and
# the try-it panel. Screenshots go to <build>/test-artifacts/dashboard-*.png. Skips (77)
# without /usr/bin/chromium or tests/browser/node_modules (`npm ci` there).
find_program(NODE_EXECUTABLE node)
if(NODE_EXECUTABLE)
  add_test(NAME dashboard_browser
           COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/dashboard_test.mjs
                   $<TARGET_FILE:sieve> ${CMAKE_BINARY_DIR}/test-artifacts)
  set_tests_properties(dashboard_browser PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 420
                       ENVIRONMENT "SIEVE_HOME=${SIEVE_SOURCE_DIR}")
endif()
