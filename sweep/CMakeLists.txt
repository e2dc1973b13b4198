# sweep: parameter studies (issue 14): the sweep spec and its members, the sweep directory, the
# local pool, Slurm array jobs, and the import into the run store. Built on run/, db/ and tools/'s
# output files; hydroarm-sim and the server use it.
find_package(ZLIB REQUIRED)  # samples.csv.gz
add_library(hydroarm_sweep
  spec.cpp
  layout.cpp
  local_pool.cpp
  import.cpp
  slurm.cpp
)
target_include_directories(hydroarm_sweep PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_sweep PUBLIC hydroarm_run hydroarm_db hydroarm_tools PRIVATE ZLIB::ZLIB hydroarm_warnings)
