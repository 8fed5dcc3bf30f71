# Sieve: a pruning-aware, preference-conditioned vision-language-action policy —
# simulation benchmark, model, learners, server. One library per folder; the CLI links them.
cmake_minimum_required(VERSION 3.22)
project(sieve VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SIEVE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SIEVE_BUILD_TESTS "Build the test suite" ON)
option(SIEVE_FUZZ "Build the libFuzzer target over request parsing, tests/server (needs clang)" OFF)
option(SIEVE_NATIVE "Optimise for the build machine's CPU (-march=native) instead of x86-64-v3" OFF)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# One instruction set on every x86-64 machine (AVX2 + FMA, x86-64-v3): Eigen's kernels then
# take the same paths and the same float results everywhere; -march=native would use AVX-512
# where a host has it and change the weights a training run ends with.
if(SIEVE_NATIVE)
  add_compile_options(-march=native)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  add_compile_options(-march=x86-64-v3 -mtune=generic)
endif()
if(SIEVE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(mujoco REQUIRED)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
# HTTP: the server (sieve_server) and the remote-policy client (sieve_eval)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(ZLIB REQUIRED)
# OpenMPI: runs on several processes or machines under mpirun (common/ranks.h)
find_package(MPI REQUIRED COMPONENTS C)

# Where the CLI finds scenes and assets when run from a build tree; SIEVE_HOME overrides it.
set(SIEVE_SOURCE_DIR "${CMAKE_CURRENT_SOURCE_DIR}")

# Layers in dependency order: common <- image, sim, lang, policy <- eval <- learn, server <- app.
add_subdirectory(common)
add_subdirectory(image)
add_subdirectory(sim)
add_subdirectory(lang)
add_subdirectory(policy)
add_subdirectory(eval)
add_subdirectory(learn)
add_subdirectory(server)
add_subdirectory(app)

if(SIEVE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
