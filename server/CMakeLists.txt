# server: the real-time rig, the REST/WebSocket service (Boost.Beast) and `hydroarm-server`.
# Beast stays in http_server.cpp (one translation unit, ~25 s to compile): none of the service
# files (service*.cpp, routes, problem, static_files) includes it.
find_package(Boost 1.81 REQUIRED COMPONENTS headers)
find_package(spdlog REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)  # Debian's prometheus-cpp-dev: the core library (metrics.cpp only)
file(READ "${CMAKE_CURRENT_SOURCE_DIR}/openapi.json" HYDROARM_OPENAPI_JSON)
configure_file(openapi_json.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/openapi_json.cpp" @ONLY)
file(READ "${CMAKE_CURRENT_SOURCE_DIR}/settings_descriptions.json" HYDROARM_SETTINGS_DESCRIPTIONS_JSON)
configure_file(settings_descriptions_json.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/settings_descriptions_json.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS openapi.json settings_descriptions.json)
add_library(hydroarm_server metrics.cpp problem.cpp rig.cpp rig_patch.cpp routes.cpp run_sinks.cpp service.cpp service_batch.cpp service_sweeps.cpp
            service_rig.cpp service_runs.cpp settings_schema.cpp static_files.cpp trends.cpp ws_protocol.cpp
            foxglove_protocol.cpp ws_frames.cpp
            "${CMAKE_CURRENT_BINARY_DIR}/openapi_json.cpp" "${CMAKE_CURRENT_BINARY_DIR}/settings_descriptions_json.cpp")
target_include_directories(hydroarm_server PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_server PUBLIC hydroarm_run hydroarm_db hydroarm_sweep hydroarm_health hydroarm_interop hydroarm_mcap Threads::Threads PRIVATE spdlog::spdlog prometheus-cpp::core hydroarm_warnings)

add_library(hydroarm_http http_server.cpp)
target_link_libraries(hydroarm_http PUBLIC hydroarm_server PRIVATE Boost::headers spdlog::spdlog hydroarm_warnings)
add_executable(hydroarm-server hydroarm_server_main.cpp)
target_link_libraries(hydroarm-server PRIVATE hydroarm_http CLI11::CLI11 spdlog::spdlog hydroarm_warnings)
install(TARGETS hydroarm-server RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
