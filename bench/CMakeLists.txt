# Benchmarks: built with the project, run on purpose (never part of ctest).
add_executable(bench_plant bench_plant.cpp)
target_link_libraries(bench_plant PRIVATE hydroarm_sim benchmark::benchmark hydroarm_warnings)
