# Farm model: ponds, zones, dispensers, policies and users, loaded and validated from feeder-farm/1 JSON.
find_package(nlohmann_json REQUIRED)
file(GLOB FEEDER_FARM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_farm STATIC ${FEEDER_FARM_SOURCES})
target_include_directories(feeder_farm PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_farm PUBLIC feeder_time nlohmann_json::nlohmann_json)
