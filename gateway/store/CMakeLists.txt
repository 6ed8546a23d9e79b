# The gateway's history store (feeder_store): SQLite through a small RAII wrapper; bench_store beside it.
find_package(SQLite3 REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(Threads REQUIRED)

file(GLOB FEEDER_STORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_store STATIC ${FEEDER_STORE_SOURCES})
target_include_directories(feeder_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_store PUBLIC feeder_time SQLite::SQLite3 nlohmann_json::nlohmann_json Threads::Threads)

# Dose inserts per second with synchronous=FULL and NORMAL, as JSON on stdout. Not a test.
add_executable(bench_store ${CMAKE_CURRENT_SOURCE_DIR}/bench_store.cpp)
target_link_libraries(bench_store PRIVATE feeder_store)
