# REST/WebSocket API of the gateway: router, auth, limits, problem+json, embedded OpenAPI, Beast server.
find_package(Boost 1.81 REQUIRED CONFIG)  # headers only: Beast and Asio need no compiled Boost library
find_package(Threads REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)

# openapi.json is the source; the binary serves an embedded copy so it cannot drift from an install path.
set(FEEDER_OPENAPI_JSON ${CMAKE_CURRENT_SOURCE_DIR}/openapi.json)
set(FEEDER_OPENAPI_CPP ${CMAKE_CURRENT_BINARY_DIR}/openapi_embedded.cpp)
add_custom_command(OUTPUT ${FEEDER_OPENAPI_CPP}
  COMMAND ${CMAKE_COMMAND} -DINPUT=${FEEDER_OPENAPI_JSON} -DOUTPUT=${FEEDER_OPENAPI_CPP} -DSYMBOL=kOpenApiJson
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed.cmake
  DEPENDS ${FEEDER_OPENAPI_JSON} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed.cmake
  COMMENT "Embedding gateway/api/openapi.json"
  VERBATIM)

file(GLOB FEEDER_API_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_api STATIC ${FEEDER_API_SOURCES} ${FEEDER_OPENAPI_CPP})
target_include_directories(feeder_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Boost is public only for users that drive the io_context themselves (main, the socket test).
target_link_libraries(feeder_api
  PUBLIC nlohmann_json::nlohmann_json Boost::headers Threads::Threads
  PRIVATE spdlog::spdlog PkgConfig::SODIUM)

# OpenAPI validity with the official 3.1 schema (npm @seriousme/openapi-schema-validator, pinned by the
# lock file). npm ci installs into the build tree so the source tree stays clean.
if(FEEDER_TESTS)
  find_program(FEEDER_NPM npm)
  find_program(FEEDER_NODE node)
  if(FEEDER_NPM AND FEEDER_NODE)
    get_filename_component(FEEDER_OPENAPI_CHECK_SRC ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/gateway/api/openapi-check ABSOLUTE)
    set(FEEDER_OPENAPI_CHECK_DIR ${CMAKE_BINARY_DIR}/openapi-check)
    add_test(NAME openapi_check_install
      COMMAND ${CMAKE_COMMAND} -E env npm_config_update_notifier=false
              sh -c "${CMAKE_COMMAND} -E copy_directory '${FEEDER_OPENAPI_CHECK_SRC}' '${FEEDER_OPENAPI_CHECK_DIR}' && ${FEEDER_NPM} ci --prefix '${FEEDER_OPENAPI_CHECK_DIR}' --ignore-scripts --no-audit --no-fund")
    set_tests_properties(openapi_check_install PROPERTIES FIXTURES_SETUP openapi_check LABELS functional TIMEOUT 300)
    add_test(NAME openapi_valid
      COMMAND ${FEEDER_NODE} ${FEEDER_OPENAPI_CHECK_DIR}/check.mjs ${FEEDER_OPENAPI_JSON}
      WORKING_DIRECTORY ${FEEDER_OPENAPI_CHECK_DIR})
    set_tests_properties(openapi_valid PROPERTIES FIXTURES_REQUIRED openapi_check LABELS functional TIMEOUT 60)
  else()
    message(STATUS "feeder_api: node/npm not found, openapi_valid test not added")
  endif()
endif()
