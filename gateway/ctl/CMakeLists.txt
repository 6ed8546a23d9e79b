# feederctl, the command-line client of the gateway's REST API, and feeder_ctl, its testable parts
# (argument -> request mapping, tables, problem rendering, exit codes, the HTTP client).
find_package(Boost REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

file(GLOB FEEDER_CTL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(FILTER FEEDER_CTL_SOURCES EXCLUDE REGEX ".*/main_.*\\.cpp$")
add_library(feeder_ctl STATIC ${FEEDER_CTL_SOURCES})
target_include_directories(feeder_ctl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Beast and Asio stay private: only src/http_client.cpp includes them, the headers are plain types.
# feeder_api for its URL encoding (src/http.cpp, no Beast): one encoder for both ends.
target_link_libraries(feeder_ctl
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE feeder_api Boost::headers CLI11::CLI11 Threads::Threads)

add_executable(feederctl ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feederctl.cpp)
target_link_libraries(feederctl PRIVATE feeder_ctl)
