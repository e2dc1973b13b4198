# sim: the plant: the ODE rigid-body arm, the actuators' time integration, the coupled plant with
# its ground truth, and the sensors. Built on model/; ODE is a PRIVATE dependency (no header here
# includes it), so nothing above sim sees ODE.
add_library(hydroarm_sim
  actuator_step.cpp
  ode_arm.cpp
  plant.cpp
  sensors.cpp
  valve_profile.cpp
)
target_include_directories(hydroarm_sim PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_sim PUBLIC hydroarm_model PRIVATE PkgConfig::ODE hydroarm_warnings)
