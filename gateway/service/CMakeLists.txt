# The gateway core (feeder_service): scheduler, dose dispatch over DDS, the API's Service on the
# farm model, planner and store; and the feeder-gateway executable that wires them to the server.
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)  # the webhooks' HMAC-SHA256

file(GLOB FEEDER_SERVICE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(FILTER FEEDER_SERVICE_SOURCES EXCLUDE REGEX ".*/main_.*\\.cpp$")
add_library(feeder_service STATIC ${FEEDER_SERVICE_SOURCES})
target_include_directories(feeder_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_service
  PUBLIC feeder_bus feeder_commission feeder_time feeder_boot nlohmann_json::nlohmann_json
  PRIVATE feeder_dds feeder_bus_dds spdlog::spdlog PkgConfig::SODIUM)
target_link_libraries(feeder_service PUBLIC feeder_farm feeder_planner feeder_store feeder_api)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_gateway.cpp)
  find_package(CLI11 REQUIRED)
  add_executable(feeder-gateway ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_gateway.cpp)
  target_link_libraries(feeder-gateway PRIVATE feeder_service spdlog::spdlog CLI11::CLI11)
endif()
