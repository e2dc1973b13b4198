# tools: the batch simulator executable `hydroarm-sim` and its file helpers.
add_library(hydroarm_tools
  output_files.cpp
  openloop.cpp
  run_experiment.cpp
  row_pipe.cpp
  run_sinks.cpp
  health_cmd.cpp
)
target_include_directories(hydroarm_tools PUBLIC "${PROJECT_SOURCE_DIR}")
find_package(ZLIB REQUIRED)  # samples.csv.gz of sweeps
target_link_libraries(hydroarm_tools PUBLIC hydroarm_run hydroarm_db hydroarm_mcap PRIVATE ZLIB::ZLIB hydroarm_warnings)

add_executable(hydroarm-sim hydroarm_sim_main.cpp)
target_link_libraries(hydroarm-sim PRIVATE hydroarm_tools hydroarm_sweep CLI11::CLI11 hydroarm_warnings)
install(TARGETS hydroarm-sim RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
