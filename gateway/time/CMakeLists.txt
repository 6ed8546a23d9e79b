# The gateway's one time vocabulary (feeder_time): dates, farm-local times, UTC instants, RFC 3339 text and the
# farm zone's local-to-UTC mapping on the tz database (Howard Hinnant's date/tz over the OS's zoneinfo).
find_package(date REQUIRED)
file(GLOB FEEDER_TIME_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_time STATIC ${FEEDER_TIME_SOURCES})
target_include_directories(feeder_time PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# PRIVATE: the headers only forward-declare date::time_zone, so users need not see date/tz.
target_link_libraries(feeder_time PRIVATE date::date-tz)
