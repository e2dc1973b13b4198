cmake_minimum_required(VERSION 3.25)
project(hydroarm VERSION 0.1.0 LANGUAGES CXX)

# hydroarm: a real-time simulator service for adaptive robust control (DIARC) of a
# 3-DOF electro-hydraulic arm. Modules are one library target each; dependencies point one way
# (ARCHITECTURE.md): model <- {sim, control, health} <- run <- {server, tools}; db beside run. sim keeps
# ODE private (no ODE in its headers); control links without sim or ODE.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HYDROARM_BUILD_TESTS "Build the GoogleTest suite" ON)
option(HYDROARM_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
# Sanitizer build of everything (scripts/test-sanitizers.sh: GCC, build-asan/).
option(HYDROARM_SANITIZE "Build every target with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
# libFuzzer targets in fuzz/ (scripts/fuzz.sh: clang, build-fuzz/); no tests, no benchmarks.
option(HYDROARM_FUZZ "Build the libFuzzer targets (clang; ASan + UBSan on every target)" OFF)

if(HYDROARM_SANITIZE AND HYDROARM_FUZZ)
  message(FATAL_ERROR "HYDROARM_SANITIZE and HYDROARM_FUZZ are separate builds: enable one of them")
endif()
# Both apply to every target (directory-wide, before any target is added), our code and the
# tests alike; the third-party libraries (ODE, SQLite, ...) are Debian's, uninstrumented.
if(HYDROARM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -O1 -g)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined)
endif()
if(HYDROARM_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "HYDROARM_FUZZ needs clang (libFuzzer): configure with CXX=clang++ (scripts/fuzz.sh does)")
  endif()
  # fuzzer-no-link: coverage instrumentation everywhere; the fuzz executables add -fsanitize=fuzzer.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fsanitize=fuzzer-no-link -g -O1)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fsanitize=fuzzer-no-link)
  set(HYDROARM_BUILD_TESTS OFF)
  set(HYDROARM_BUILD_BENCHMARKS OFF)
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

# Warnings on for our own targets only (not for third-party headers pulled as SYSTEM).
add_library(hydroarm_warnings INTERFACE)
target_compile_options(hydroarm_warnings INTERFACE -Wall -Wextra -Wpedantic)

include(GNUInstallDirs)
set(HYDROARM_DATA_DIR "${CMAKE_INSTALL_FULL_DATADIR}/hydroarm")

add_subdirectory(model)
add_subdirectory(sim)
add_subdirectory(control)
add_subdirectory(health)
add_subdirectory(run)
add_subdirectory(db)
add_subdirectory(interop)
add_subdirectory(sweep)
add_subdirectory(server)
add_subdirectory(tools)

if(HYDROARM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(HYDROARM_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
if(HYDROARM_FUZZ)
  add_subdirectory(fuzz)
endif()
