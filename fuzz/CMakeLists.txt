# fuzz/: libFuzzer targets (top-level option HYDROARM_FUZZ=ON, clang; scripts/fuzz.sh configures
# build-fuzz/, builds these targets and runs each on a copy of its corpus). Every library target
# of the build is compiled with ASan + UBSan and -fsanitize=fuzzer-no-link (top-level
# CMakeLists.txt); the fuzz executables link libFuzzer's main with -fsanitize=fuzzer.
find_package(Boost 1.81 REQUIRED COMPONENTS headers)
find_package(spdlog REQUIRED)

function(hydroarm_fuzz_target name)
  add_executable(${name} ${name}.cpp)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE ${ARGN} hydroarm_warnings)
endfunction()

# JSON text -> experiment (control::experiment_from_json), and the to_json round trip.
hydroarm_fuzz_target(fuzz_experiment hydroarm_run)
# Scenario files, health settings, and the health report over fuzzed stored summaries.
hydroarm_fuzz_target(fuzz_health hydroarm_run hydroarm_health)
# JSON text -> sweep spec (sweep::sweep_from_json, POST /api/sweeps' spec), its members, the to_json round trip.
hydroarm_fuzz_target(fuzz_sweep_spec hydroarm_sweep)
# One WebSocket client message (server/ws_protocol.hpp).
hydroarm_fuzz_target(fuzz_ws_message hydroarm_server)
# One Foxglove WebSocket protocol client message (server/foxglove_protocol.hpp) and what a session makes of it.
hydroarm_fuzz_target(fuzz_foxglove hydroarm_server)
# Raw HTTP bytes through the server's own framing (server/http_codec.hpp) into one Service.
hydroarm_fuzz_target(fuzz_http hydroarm_server Boost::headers spdlog::spdlog)
target_compile_definitions(fuzz_http PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
