# sim: plant parameters, cylinder geometry, hydraulics, the ODE arm, the plant and its sensors.
# ODE is a PRIVATE dependency: no public header includes it.

file(READ "${CMAKE_CURRENT_SOURCE_DIR}/params/default_plant.json" HYDROARM_DEFAULT_PLANT_JSON)
configure_file(default_plant_json.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/default_plant_json.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS params/default_plant.json)

add_library(hydroarm_sim
  json_fields.cpp
  params.cpp
  "${CMAKE_CURRENT_BINARY_DIR}/default_plant_json.cpp"
  arm_kinematics.cpp
  hydraulics.cpp
  ode_arm.cpp
  plant.cpp
  sensors.cpp
  valve_profile.cpp
)
target_include_directories(hydroarm_sim PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_sim
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::ODE hydroarm_warnings)

install(FILES params/default_plant.json DESTINATION "${CMAKE_INSTALL_DATADIR}/hydroarm")
