# Bus side of the gateway: libmodbus RTU master, unit clients, the exactly-once dose bridge, feeder-bridge.
find_package(PkgConfig REQUIRED)
# Debian's libmodbus-dev ships a pkg-config file only (no CMake config).
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

file(GLOB FEEDER_BUS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(FILTER FEEDER_BUS_SOURCES EXCLUDE REGEX ".*/main_.*\\.cpp$")
# the DDS side (dds_*.cpp) is a library of its own: feeder_bus stays DDS-agnostic
list(FILTER FEEDER_BUS_SOURCES EXCLUDE REGEX ".*/dds_[a-z_]*\\.cpp$")
add_library(feeder_bus STATIC ${FEEDER_BUS_SOURCES})
target_include_directories(feeder_bus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_bus
  PUBLIC feeder_protocol PkgConfig::MODBUS nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE spdlog::spdlog)

# The bridge on DDS (feeder-bridge --dds): BridgeSink publishing the feeder topics, commands back to the Bridge;
# and the gateway's RegisterPort over DDS (DdsRegisterClient).
add_library(feeder_bus_dds STATIC ${CMAKE_CURRENT_SOURCE_DIR}/src/dds_sink.cpp
                                  ${CMAKE_CURRENT_SOURCE_DIR}/src/dds_register_client.cpp)
target_link_libraries(feeder_bus_dds PUBLIC feeder_bus feeder_dds PRIVATE spdlog::spdlog)

add_executable(feeder-bridge ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_bridge.cpp)
target_link_libraries(feeder-bridge PRIVATE feeder_bus feeder_bus_dds spdlog::spdlog CLI11::CLI11)
