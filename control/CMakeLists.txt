# control: what a controller may know and do: the nominal model, trajectories, parameter
# estimators, DIARC/IARC/DARC and the baseline. Built on model/ only: no sim, no ODE on its link
# line (tests/CMakeLists.txt checks it), so a controller cannot reach the plant's truth.
add_library(hydroarm_control
  nominal_model.cpp
  trajectory.cpp
  parameters.cpp
  estimator.cpp
  controller.cpp
  arc.cpp
  arc_steps.cpp
  controller_spec.cpp
  registry.cpp
)
target_include_directories(hydroarm_control PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_control PUBLIC hydroarm_model PRIVATE hydroarm_warnings)
