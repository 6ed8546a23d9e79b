# feeder-loadgen: stand-in bridges on DDS and WebSocket clients of the stream, for the scale bench (issue 16).
find_package(Boost 1.81 REQUIRED CONFIG)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(Threads REQUIRED)

# the pure parts (send stamp, lag histogram, dose ledger): unit-tested without DDS or sockets
add_library(feeder_loadgen STATIC ${CMAKE_CURRENT_SOURCE_DIR}/src/loadgen.cpp)
target_include_directories(feeder_loadgen PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_loadgen PUBLIC feeder_protocol feeder_bus nlohmann_json::nlohmann_json)

add_executable(feeder-loadgen ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_loadgen.cpp
                              ${CMAKE_CURRENT_SOURCE_DIR}/src/units.cpp
                              ${CMAKE_CURRENT_SOURCE_DIR}/src/ws_clients.cpp)
target_link_libraries(feeder-loadgen PRIVATE feeder_loadgen feeder_dds Boost::headers CLI11::CLI11 Threads::Threads)
