# control: the nominal model (and, later, trajectories, estimators, DIARC/DARC/baseline).
# Depends on sim for parameters and cylinder geometry only; never includes ODE.
add_library(hydroarm_control
  nominal_model.cpp
  trajectory.cpp
  parameters.cpp
  estimator.cpp
  controller.cpp
  arc.cpp
  arc_steps.cpp
  experiment.cpp
  closed_loop.cpp
)
target_include_directories(hydroarm_control PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_control PUBLIC hydroarm_sim PRIVATE hydroarm_warnings)
