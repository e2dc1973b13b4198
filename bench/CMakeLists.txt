# Benchmarks: built with the project, run on purpose (never part of ctest).
add_executable(bench_plant bench_plant.cpp)
target_link_libraries(bench_plant PRIVATE hydroarm_sim benchmark::benchmark hydroarm_warnings)
add_executable(bench_control bench_control.cpp)
target_link_libraries(bench_control PRIVATE hydroarm_run benchmark::benchmark hydroarm_warnings)
target_compile_definitions(bench_control PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# WebSocket latency load client (one thread, Beast): bench/README.md.
find_package(Boost 1.81 REQUIRED COMPONENTS headers)
add_executable(ws_latency ws_latency.cpp)
target_link_libraries(ws_latency PRIVATE Boost::headers CLI11::CLI11 Threads::Threads hydroarm_warnings)
