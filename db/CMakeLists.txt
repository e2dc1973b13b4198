# db: the SQLite run store (runs, samples, events) and its batching writer thread.
find_package(SQLite3 REQUIRED)
add_library(hydroarm_db sqlite.cpp run_store.cpp)
target_include_directories(hydroarm_db PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(hydroarm_db PUBLIC nlohmann_json::nlohmann_json Threads::Threads PRIVATE SQLite::SQLite3 hydroarm_warnings)
