# sieve_common: small utilities every library shares — atomic files, checksummed binary
# containers, progress reporting, locating the install's data, starting worker processes of
# this binary and the pools of them that serve typed jobs, the ranks of an OpenMPI run.
# Depends on zlib, OpenMPI, and spdlog for the pools' warnings.
# aligned_new.cc replaces the global operator new (64-byte-aligned blocks), which makes
# float results independent of where buffers land; every binary links it through here.
add_library(sieve_common aligned_new.cc base64.cc binio.cc files.cc numbers.cc progress.cc paths.cc ranks.cc pool_kind.cc worker_pool.cc worker_process.cc)
target_include_directories(sieve_common PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_common PUBLIC ZLIB::ZLIB Threads::Threads PRIVATE MPI::MPI_C spdlog::spdlog)
target_compile_definitions(sieve_common PRIVATE SIEVE_SOURCE_DIR="${SIEVE_SOURCE_DIR}")
# Sanitizer and fuzzer builds keep their runtime's operator new (its checks need it).
if(SIEVE_SANITIZE OR SIEVE_FUZZ)
  target_compile_definitions(sieve_common PUBLIC SIEVE_SYSTEM_NEW)
endif()
