# Benchmarks: built with the project, run on purpose (never part of ctest).
add_executable(bench_plant bench_plant.cpp)
target_link_libraries(bench_plant PRIVATE hydroarm_sim benchmark::benchmark hydroarm_warnings)
add_executable(bench_control bench_control.cpp)
target_link_libraries(bench_control PRIVATE hydroarm_run hydroarm_tools benchmark::benchmark hydroarm_warnings)
target_compile_definitions(bench_control PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
