# GoogleTest suite, run through ctest.
include(GoogleTest)

set(HYDROARM_TESTS
  test_geometry
  test_ode_vs_model
  test_hydraulics
  test_convergence
  test_coupling
  test_params
  test_plant_sensors
  test_cli
  test_control_units
  test_pld_derivatives
  test_experiments
  test_live_changes
  test_run_store
  test_service
  test_routes
  test_http_codec
  test_realtime_alloc
  test_runner
  test_row_pipe
  test_realtime
  test_trends
  test_health
  test_channels
  test_metrics
  test_foxglove_protocol
  test_ws_frames
  test_sweep
  test_slurm
  test_sweeps_service
)
foreach(t IN LISTS HYDROARM_TESTS)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE hydroarm_run hydroarm_tools hydroarm_db hydroarm_sweep hydroarm_server GTest::gtest_main hydroarm_warnings)
  target_compile_definitions(${t} PRIVATE
    HYDROARM_SIM_EXE="$<TARGET_FILE:hydroarm-sim>"
    HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${t} DISCOVERY_TIMEOUT 60)
endforeach()
add_dependencies(test_cli hydroarm-sim)
target_link_libraries(test_channels PRIVATE hydroarm_interop)

# control/ links without sim or ODE: the controllers' unit tests build on hydroarm_control alone,
# and their binary must not load libode (a dependency that crept in would show here).
set(HYDROARM_CONTROL_TESTS test_nominal_model test_control_law)
foreach(t IN LISTS HYDROARM_CONTROL_TESTS)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE hydroarm_control GTest::gtest_main hydroarm_warnings)
  target_compile_definitions(${t} PRIVATE HYDROARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${t} DISCOVERY_TIMEOUT 60)
  add_test(NAME ${t}_links_without_ode COMMAND sh -c "! ldd '$<TARGET_FILE:${t}>' | grep -q libode")
endforeach()
# The MCAP writer on its own (interop/: no server, no simulator), with libzstd to read chunks back.
add_executable(test_mcap test_mcap.cpp)
target_link_libraries(test_mcap PRIVATE hydroarm_mcap PkgConfig::ZSTD GTest::gtest_main hydroarm_warnings)
gtest_discover_tests(test_mcap DISCOVERY_TIMEOUT 60)
find_package(Boost 1.81 REQUIRED COMPONENTS headers)
target_link_libraries(test_http_codec PRIVATE Boost::headers)  # Beast: the transport's framing

# Integration: the real server with real HTTP and WebSocket clients (Debian's python3-websockets).
add_test(NAME server_integration
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_server.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}")
set_tests_properties(server_integration PROPERTIES TIMEOUT 180)
# GET /metrics of the real server: promtool (Debian's prometheus, the test set) checks it, the
# counters move as a run streams; promtool checks docker/prometheus.yml.
add_test(NAME server_metrics
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_metrics.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}")
set_tests_properties(server_metrics PROPERTIES TIMEOUT 120)
# A real full disk: the store on a 3 MiB tmpfs (needs root with mount rights: CI, not docker build).
add_test(NAME server_full_disk
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_server.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}" --full-disk)
set_tests_properties(server_full_disk PROPERTIES TIMEOUT 120 LABELS privileged)
# A sweep through a real single-node Slurm cluster with accounting (Debian's slurmctld, slurmd,
# munge, slurmdbd, mariadb-server: the test set) the test starts and stops itself; the same
# members as the local pool, sacct's states in the status. Without Slurm or MariaDB it
# fails when CI=true and is skipped (77) otherwise.
add_test(NAME sweep_slurm
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_sweep_slurm.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}")
set_tests_properties(sweep_slurm PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
# The server's Slurm executor on the same kind of cluster: POST /api/sweeps {"executor": "slurm"},
# the poller's import, the runs' axes, the local pool's summaries, DELETE scancelling the jobs.
add_test(NAME sweep_server_slurm
         COMMAND /usr/bin/python3 "${CMAKE_CURRENT_SOURCE_DIR}/integration/test_sweep_server_slurm.py" "${PROJECT_BINARY_DIR}" "${PROJECT_SOURCE_DIR}")
set_tests_properties(sweep_server_slurm PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
# One test cluster at a time: each takes both cores' scheduling for its members.
set_tests_properties(sweep_slurm sweep_server_slurm PROPERTIES RESOURCE_LOCK slurm_cluster)

# The dashboard in Debian's Chromium, driven by playwright-core (tests/browser: npm ci by
# scripts/test.sh). Screenshots go to build/test-output/.
find_program(NODE_EXECUTABLE node REQUIRED)
# One ctest per file: dashboard (views, form, status, layout), scope (plot interactions), runs
# (stored runs: playback, compare, the paper view), health (the Health view on a store filled by
# hydroarm-sim health run), sweeps (the Sweeps view on sweeps the server runs). Each starts its own server and browser.
foreach(view dashboard scope runs health sweeps)
  add_test(NAME ${view}_browser
           COMMAND "${NODE_EXECUTABLE}" --test "${CMAKE_CURRENT_SOURCE_DIR}/browser/${view}.test.mjs")
  set_tests_properties(${view}_browser PROPERTIES TIMEOUT 400 RUN_SERIAL TRUE ENVIRONMENT
    "HYDROARM_BUILD=${PROJECT_BINARY_DIR};HYDROARM_SOURCE=${PROJECT_SOURCE_DIR};HYDROARM_TEST_OUTPUT=${PROJECT_BINARY_DIR}/test-output")
endforeach()

# MCAP export read back by the reference reader @mcap/core (tests/interop: npm ci by
# scripts/build.sh): hydroarm-sim --mcap and GET /api/runs/{id}/export.mcap, a 10 min run included.
add_test(NAME mcap_interop COMMAND "${NODE_EXECUTABLE}" --test "${CMAKE_CURRENT_SOURCE_DIR}/interop/mcap.test.mjs")
set_tests_properties(mcap_interop PROPERTIES TIMEOUT 300 ENVIRONMENT
  "HYDROARM_BUILD=${PROJECT_BINARY_DIR};HYDROARM_SOURCE=${PROJECT_SOURCE_DIR}")
# /ws with the reference Foxglove WebSocket client (tests/interop: npm ci by scripts/build.sh
# --test), against a real server: channels, subscriptions, parameters, services, the token rule.
add_test(NAME foxglove_interop COMMAND "${NODE_EXECUTABLE}" --test "${CMAKE_CURRENT_SOURCE_DIR}/interop/foxglove.test.mjs")
set_tests_properties(foxglove_interop PROPERTIES TIMEOUT 180 ENVIRONMENT
  "HYDROARM_BUILD=${PROJECT_BINARY_DIR};HYDROARM_SOURCE=${PROJECT_SOURCE_DIR}")

# The deployment's compose file as docker-compose and podman-compose render it (no engine
# needed): the token, the published address and port with and without settings. Fails (never
# skips) where docker-compose is missing, i.e. the test command's install step was not run.
add_test(NAME docker_compose_config
         COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/compose/check_compose.sh"
                 "${PROJECT_SOURCE_DIR}/docker/docker-compose.yml")
