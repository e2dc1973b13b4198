# run: one experiment = a plant scenario (sim) + a controller spec (control): the experiment
# file, the closed loop of one run with its live changes and timed events, the summary. The only
# module that sees both the plant and the controller; server/ and tools/ build on it. The Runner
# drives every run (pacing, change source, sinks).
add_library(hydroarm_run
  experiment.cpp
  closed_loop.cpp
  replay.cpp
  runner.cpp
  realtime.cpp
  health_scenario.cpp
)
target_include_directories(hydroarm_run PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_run PUBLIC hydroarm_control hydroarm_sim hydroarm_health PRIVATE hydroarm_warnings)
