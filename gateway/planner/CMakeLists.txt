# Feed planner: daily ration, meal split, zone weights and dispenser allocation; pure functions, no I/O, no clock
# (the farm's zone comes in as a time::Zone on the tz database).
file(GLOB FEEDER_PLANNER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_planner STATIC ${FEEDER_PLANNER_SOURCES})
target_include_directories(feeder_planner PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_planner PUBLIC feeder_farm feeder_time)
