# GoogleTest suite, run through ctest.
include(GoogleTest)

set(HYDROARM_TESTS
  test_geometry
  test_nominal_model
  test_ode_vs_model
  test_hydraulics
  test_convergence
  test_params
  test_plant_sensors
  test_cli
  test_control_units
  test_experiments
  test_run_store
  test_service
  test_realtime_alloc
)
foreach(t IN LISTS HYDROARM_TESTS)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE hydroarm_control hydroarm_tools hydroarm_db hydroarm_server GTest::gtest_main hydroarm_warnings)
  target_compile_definitions(${t} PRIVATE
    HYDROARM_SIM_EXE="$<TARGET_FILE:hydroarm-sim>"
    HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${t} DISCOVERY_TIMEOUT 60)
endforeach()
add_dependencies(test_cli hydroarm-sim)

# Integration: the real server with real HTTP and WebSocket clients (Debian's python3-websockets).
add_test(NAME server_integration
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_server.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}")
set_tests_properties(server_integration PROPERTIES TIMEOUT 180)
