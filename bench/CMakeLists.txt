# Benchmarks: built with the project, run on purpose (never part of ctest).
add_executable(bench_plant bench_plant.cpp)
target_link_libraries(bench_plant PRIVATE hydroarm_sim benchmark::benchmark hydroarm_warnings)
add_executable(bench_control bench_control.cpp)
target_link_libraries(bench_control PRIVATE hydroarm_run hydroarm_tools benchmark::benchmark hydroarm_warnings)
target_compile_definitions(bench_control PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The run store: ingest samples/s (one and several writers), bytes per sample, export MB/s.
add_executable(bench_store bench_store.cpp)
target_link_libraries(bench_store PRIVATE hydroarm_server hydroarm_db CLI11::CLI11 hydroarm_warnings)
target_compile_definitions(bench_store PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# WebSocket latency load client (one thread, Beast): bench/README.md.
find_package(Boost 1.81 REQUIRED COMPONENTS headers)
add_executable(ws_latency ws_latency.cpp)
target_link_libraries(ws_latency PRIVATE Boost::headers CLI11::CLI11 Threads::Threads hydroarm_warnings)
