# model: what the plant and the controller share, and nothing else: the parameters (plain structs,
# strict JSON), cylinder geometry, arm kinematics, the pure hydraulic relations (chamber volumes,
# valve flow map, pressure rates, piston force) and the Measurement a controller sees.
# No ODE, no state, no time integration: sim/ and control/ each build on it and not on each other.

file(READ "${CMAKE_CURRENT_SOURCE_DIR}/params/default_plant.json" HYDROARM_DEFAULT_PLANT_JSON)
configure_file(default_plant_json.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/default_plant_json.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS params/default_plant.json)

add_library(hydroarm_model
  json_fields.cpp
  params.cpp
  "${CMAKE_CURRENT_BINARY_DIR}/default_plant_json.cpp"
  arm_kinematics.cpp
  hydraulics.cpp
)
target_include_directories(hydroarm_model PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_model PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json PRIVATE hydroarm_warnings)

install(FILES params/default_plant.json DESTINATION "${CMAKE_INSTALL_DATADIR}/hydroarm")
