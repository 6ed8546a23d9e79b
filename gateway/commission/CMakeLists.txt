# Commissioning: the analysis from recorded samples to a configuration (shared with the
# simulator's harness) and the procedure that drives a unit through it.
find_package(nlohmann_json REQUIRED)
file(GLOB FEEDER_COMMISSION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_commission STATIC ${FEEDER_COMMISSION_SOURCES})
target_include_directories(feeder_commission PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_commission PUBLIC feeder_calib feeder_core nlohmann_json::nlohmann_json)
