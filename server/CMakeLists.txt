# sieve_server: the REST policy server — route table over cpp-httplib, request parsing and
# validation, image codecs, the batching inference engine, Prometheus metrics, and the
# evaluation jobs (runner, SQLite job store, WebM episode videos). Links the policy (model),
# lang (preference parser), eval (the evaluation grid, run in sim), image (PNG, the kept-patch
# overlay) and OpenCV (image decoding, VideoWriter); cpp-httplib is Debian's compiled library
# (found by the top-level CMakeLists through pkg-config), OpenSSL only for SHA-256 of
# checkpoints, SQLite for the job store, libpq for the shared PostgreSQL job store.
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(SQLite3 REQUIRED)
find_package(PostgreSQL REQUIRED)  # libpq (Debian libpq-dev), the shared job store
add_library(sieve_server
  image_codec.cc
  metrics.cc
  engine.cc
  act.cc
  job_store.cc
  job_store_pg.cc
  video.cc
  eval_jobs.cc
  render_service.cc
  http.cc
  options.cc
  routes.cc
  server.cc)
target_include_directories(sieve_server PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_server
  PUBLIC sieve_eval sieve_image sieve_lang sieve_policy sieve_sim sieve_common nlohmann_json::nlohmann_json ${OpenCV_LIBS}
         PkgConfig::HTTPLIB
  PRIVATE OpenSSL::Crypto SQLite::SQLite3 PostgreSQL::PostgreSQL Threads::Threads)
