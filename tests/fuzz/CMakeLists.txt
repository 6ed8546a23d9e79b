# libFuzzer targets, compiled by clang++ directly (the main build may be g++) and run briefly by ctest (label fuzz).
find_program(FEEDER_FUZZ_CXX NAMES clang++-14 clang++ DOC "clang++ with libFuzzer, for the fuzz targets")
# Without clang and its libFuzzer runtime the fuzz tests are still registered, failing with what to install:
# a fuzzer that cannot run must not look like a pass.
function(feeder_fuzz_unavailable why)
  message(STATUS "fuzz: ${why}; the fuzz test is registered to fail until it is installed")
  add_test(NAME fuzz_unavailable COMMAND ${CMAKE_COMMAND} -E echo
    "fuzz: cannot run, ${why}: run deploy/install-deps.sh (packages clang libclang-rt-14-dev), then reconfigure")
  set_tests_properties(fuzz_unavailable PROPERTIES LABELS fuzz FAIL_REGULAR_EXPRESSION "cannot run")
endfunction()
if(NOT FEEDER_FUZZ_CXX)
  feeder_fuzz_unavailable("no clang++")
  return()
endif()

set(FEEDER_FUZZ_FLAGS -std=c++17 -g -O1 -Wall -Wextra
    -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)

# clang without compiler-rt's libFuzzer links nothing: probe once per compiler, keep the answer.
if(NOT FEEDER_FUZZ_PROBED STREQUAL FEEDER_FUZZ_CXX)
  set(probe_dir ${CMAKE_CURRENT_BINARY_DIR}/probe)
  file(WRITE ${probe_dir}/probe.cpp
    "#include <stddef.h>\n#include <stdint.h>\n"
    "extern \"C\" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }\n")
  execute_process(
    COMMAND ${FEEDER_FUZZ_CXX} ${FEEDER_FUZZ_FLAGS} probe.cpp -o probe
    WORKING_DIRECTORY ${probe_dir}
    RESULT_VARIABLE probe_rc OUTPUT_QUIET ERROR_QUIET)
  if(probe_rc EQUAL 0)
    set(FEEDER_FUZZ_OK ON CACHE INTERNAL "")
  else()
    set(FEEDER_FUZZ_OK OFF CACHE INTERNAL "")
  endif()
  set(FEEDER_FUZZ_PROBED "${FEEDER_FUZZ_CXX}" CACHE INTERNAL "")
endif()
if(NOT FEEDER_FUZZ_OK)
  feeder_fuzz_unavailable("${FEEDER_FUZZ_CXX} cannot link -fsanitize=fuzzer")
  return()
endif()
message(STATUS "fuzz: building fuzz targets with ${FEEDER_FUZZ_CXX}")

set(FEEDER_CORE_DIR ${PROJECT_SOURCE_DIR}/firmware/core)
set(FUZZ_RTU_SLAVE ${CMAKE_CURRENT_BINARY_DIR}/fuzz_rtu_slave)
add_custom_command(
  OUTPUT ${FUZZ_RTU_SLAVE}
  COMMAND ${FEEDER_FUZZ_CXX} ${FEEDER_FUZZ_FLAGS} -I${FEEDER_CORE_DIR}/include
          ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_rtu_slave.cpp ${FEEDER_CORE_DIR}/src/modbus_rtu.cpp
          -o ${FUZZ_RTU_SLAVE}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_rtu_slave.cpp
          ${FEEDER_CORE_DIR}/src/modbus_rtu.cpp
          ${FEEDER_CORE_DIR}/include/feeder/modbus_rtu.hpp
  COMMENT "fuzz: fuzz_rtu_slave (clang++, libFuzzer + ASan + UBSan)"
  VERBATIM)

# The master side: the generated host codec's decoders, and UnitClient's parsing over a fake
# RtuLine (unit_client.cpp as is; rtu_line.cpp and so libmodbus are not linked).
set(FEEDER_BUS_DIR ${PROJECT_SOURCE_DIR}/gateway/bus)
set(FUZZ_MASTER_DECODE ${CMAKE_CURRENT_BINARY_DIR}/fuzz_master_decode)
add_custom_command(
  OUTPUT ${FUZZ_MASTER_DECODE}
  COMMAND ${FEEDER_FUZZ_CXX} ${FEEDER_FUZZ_FLAGS}
          -I${FEEDER_PROTOCOL_OUT} -I${FEEDER_BUS_DIR}/include
          ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_master_decode.cpp ${FEEDER_BUS_DIR}/src/unit_client.cpp
          -o ${FUZZ_MASTER_DECODE}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_master_decode.cpp
          ${FEEDER_BUS_DIR}/src/unit_client.cpp
          ${FEEDER_BUS_DIR}/include/feeder/bus/unit_client.hpp
          ${FEEDER_BUS_DIR}/include/feeder/bus/rtu_line.hpp
          ${FEEDER_PROTOCOL_OUT}/feeder/proto/codec.hpp
          ${FEEDER_PROTOCOL_OUT}/feeder/proto/registers.hpp
  COMMENT "fuzz: fuzz_master_decode (clang++, libFuzzer + ASan + UBSan)"
  VERBATIM)
add_custom_target(fuzz_targets ALL DEPENDS ${FUZZ_RTU_SLAVE} ${FUZZ_MASTER_DECODE})
# The list `make fuzz` (scripts/fuzz.py) runs: one line per target, "name;binary;seed dir;...".
set(FEEDER_FUZZ_MANIFEST ${CMAKE_CURRENT_BINARY_DIR}/fuzz_targets.txt)
file(WRITE ${FEEDER_FUZZ_MANIFEST} "fuzz_rtu_slave;${FUZZ_RTU_SLAVE}\nfuzz_master_decode;${FUZZ_MASTER_DECODE}\n")
add_dependencies(fuzz_targets feeder_protocol_generate)  # codec.hpp exists before the compile

# A fresh, empty corpus on every run, so the run time and the result do not drift with history;
# crash inputs land in fuzz-artifacts/ of the build tree.
add_test(NAME fuzz_rtu_slave
  COMMAND ${CMAKE_COMMAND}
          -DFUZZER=${FUZZ_RTU_SLAVE}
          -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus/fuzz_rtu_slave
          -DARTIFACTS=${CMAKE_CURRENT_BINARY_DIR}/fuzz-artifacts
          "-DFUZZ_ARGS=-max_total_time=20;-rss_limit_mb=1024"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.cmake)
set_tests_properties(fuzz_rtu_slave PROPERTIES LABELS fuzz TIMEOUT 120)

add_test(NAME fuzz_master_decode
  COMMAND ${CMAKE_COMMAND}
          -DFUZZER=${FUZZ_MASTER_DECODE}
          -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus/fuzz_master_decode
          -DARTIFACTS=${CMAKE_CURRENT_BINARY_DIR}/fuzz-artifacts
          "-DFUZZ_ARGS=-max_total_time=15;-rss_limit_mb=1024"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.cmake)
set_tests_properties(fuzz_master_decode PROPERTIES LABELS fuzz TIMEOUT 120)

# feeder_fuzz_target(NAME SOURCES a.cpp ... [INCLUDES dirs] [FLAGS f] [LIBS libs] [DEPENDS files] [SEEDS dirs]
#                    [SECONDS n]): one more libFuzzer binary, built like the two above, and its bounded ctest
# run: a fresh corpus each time, read-only seeds from the tree (tests/fuzz/corpus/NAME and any SEEDS) so the run
# starts from real inputs, and SECONDS (default 5) so the whole fuzz label stays within CI's budget. `make fuzz`
# runs the same binaries for FUZZ_SECONDS each (scripts/fuzz.py).
set(FEEDER_FUZZ_SEED_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/corpus)
function(feeder_fuzz_target name)
  cmake_parse_arguments(F "" "SECONDS" "SOURCES;INCLUDES;FLAGS;LIBS;DEPENDS;SEEDS" ${ARGN})
  if(NOT F_SECONDS)
    set(F_SECONDS 5)
  endif()
  set(exe ${CMAKE_CURRENT_BINARY_DIR}/${name})
  set(includes)
  foreach(d IN LISTS F_INCLUDES)
    list(APPEND includes -I${d})
  endforeach()
  add_custom_command(
    OUTPUT ${exe}
    COMMAND ${FEEDER_FUZZ_CXX} ${FEEDER_FUZZ_FLAGS} ${F_FLAGS} ${includes} ${F_SOURCES} ${F_LIBS} -o ${exe}
    DEPENDS ${F_SOURCES} ${F_DEPENDS}
    COMMENT "fuzz: ${name} (clang++, libFuzzer + ASan + UBSan)"
    VERBATIM)
  add_custom_target(${name}_build ALL DEPENDS ${exe})
  add_dependencies(fuzz_targets ${name}_build)
  set(seeds ${FEEDER_FUZZ_SEED_ROOT}/${name} ${F_SEEDS})
  file(APPEND ${FEEDER_FUZZ_MANIFEST} "${name};${exe};${seeds}\n")
  add_test(NAME ${name}
    COMMAND ${CMAKE_COMMAND}
            -DFUZZER=${exe}
            -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/corpus/${name}
            -DARTIFACTS=${CMAKE_CURRENT_BINARY_DIR}/fuzz-artifacts
            "-DSEEDS=${seeds}"
            "-DFUZZ_ARGS=-max_total_time=${F_SECONDS};-rss_limit_mb=1024"
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.cmake)
  set_tests_properties(${name} PROPERTIES LABELS fuzz TIMEOUT 120)
endfunction()

# Firmware: the flash journal's records, over the RAM flash (pages built by the harness, CRCs made right).
set(FEEDER_BOARD_DRIVERS ${PROJECT_SOURCE_DIR}/firmware/board/drivers)
feeder_fuzz_target(fuzz_flash_journal
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_flash_journal.cpp ${FEEDER_BOARD_DRIVERS}/src/flash_journal.cpp
  INCLUDES ${FEEDER_BOARD_DRIVERS}/include ${FEEDER_CORE_DIR}/include
  DEPENDS ${FEEDER_BOARD_DRIVERS}/include/feeder/board/flash_journal.hpp
          ${FEEDER_BOARD_DRIVERS}/include/feeder/board/ram_flash.hpp)

# The bridge's dose store lines (doses.jsonl), loaded and compacted.
feeder_fuzz_target(fuzz_dose_store
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_dose_store.cpp ${FEEDER_BUS_DIR}/src/dose_store.cpp
  INCLUDES ${FEEDER_BUS_DIR}/include
  DEPENDS ${FEEDER_BUS_DIR}/include/feeder/bus/dose_store.hpp)

# The simulator's scenario loader, seeded with the public scenarios.
set(FEEDER_SIM_DIR ${PROJECT_SOURCE_DIR}/firmware/sim)
feeder_fuzz_target(fuzz_scenario
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_scenario.cpp ${FEEDER_SIM_DIR}/src/scenario.cpp
  INCLUDES ${FEEDER_SIM_DIR}/include ${FEEDER_CORE_DIR}/include
  DEPENDS ${FEEDER_SIM_DIR}/include/feeder/sim/scenario.hpp
  SEEDS ${PROJECT_SOURCE_DIR}/scenarios)

# The farm config loader and the merge patches (gateway/farm), seeded with the example farm and patches of each
# scope. date-tz: gateway/time's time zones.
set(FEEDER_FARM_DIR ${PROJECT_SOURCE_DIR}/gateway/farm)
set(FEEDER_TIME_DIR ${PROJECT_SOURCE_DIR}/gateway/time)
file(GLOB FEEDER_FUZZ_FARM_SOURCES CONFIGURE_DEPENDS ${FEEDER_FARM_DIR}/src/*.cpp)
feeder_fuzz_target(fuzz_farm_config
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_farm_config.cpp ${FEEDER_FUZZ_FARM_SOURCES} ${FEEDER_TIME_DIR}/src/time.cpp
  INCLUDES ${FEEDER_FARM_DIR}/include ${FEEDER_FARM_DIR}/src ${FEEDER_TIME_DIR}/include
  FLAGS -DFEEDER_FARM_EXAMPLE="${PROJECT_SOURCE_DIR}/config/farm-example.json"
  LIBS -ldate-tz
  DEPENDS ${FEEDER_FARM_DIR}/include/feeder/farm/config.hpp ${FEEDER_FARM_DIR}/include/feeder/farm/farm.hpp
          ${FEEDER_FARM_DIR}/src/json_reader.hpp ${PROJECT_SOURCE_DIR}/config/farm-example.json)

# The API's pure handler (gateway/api without its one Beast TU, http_server.cpp) over the tests' FakeService:
# HTTP requests of any shape, and each write route's JSON body against its openapi.json schema (seeds: one
# request per route). The embedded openapi.json is generated here again: the api library's copy is an output of
# another directory, which a custom command here cannot depend on portably. spdlog is the system's shared library
# (not instrumented; the target turns logging off), with the definitions its CMake package gives its users.
set(FEEDER_API_DIR ${PROJECT_SOURCE_DIR}/gateway/api)
set(FEEDER_FUZZ_OPENAPI_CPP ${CMAKE_CURRENT_BINARY_DIR}/openapi_embedded.cpp)
add_custom_command(OUTPUT ${FEEDER_FUZZ_OPENAPI_CPP}
  COMMAND ${CMAKE_COMMAND} -DINPUT=${FEEDER_API_DIR}/openapi.json -DOUTPUT=${FEEDER_FUZZ_OPENAPI_CPP}
          -DSYMBOL=kOpenApiJson -P ${FEEDER_API_DIR}/cmake/embed.cmake
  DEPENDS ${FEEDER_API_DIR}/openapi.json ${FEEDER_API_DIR}/cmake/embed.cmake
  COMMENT "fuzz: embedding gateway/api/openapi.json"
  VERBATIM)
set(FEEDER_FUZZ_API_SOURCES
    ${FEEDER_API_DIR}/src/api.cpp ${FEEDER_API_DIR}/src/http.cpp ${FEEDER_API_DIR}/src/json_schema.cpp
    ${FEEDER_API_DIR}/src/metrics.cpp ${FEEDER_API_DIR}/src/rate_limit.cpp ${FEEDER_API_DIR}/src/routes.cpp
    ${FEEDER_API_DIR}/src/service.cpp ${FEEDER_FUZZ_OPENAPI_CPP})
file(GLOB FEEDER_FUZZ_API_HEADERS CONFIGURE_DEPENDS ${FEEDER_API_DIR}/include/feeder/api/*.hpp
     ${FEEDER_API_DIR}/src/*.hpp)
set(FEEDER_FUZZ_SPDLOG_FLAGS -DSPDLOG_SHARED_LIB -DSPDLOG_COMPILED_LIB -DSPDLOG_FMT_EXTERNAL -DFMT_SHARED)
feeder_fuzz_target(fuzz_api_http
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_api_http.cpp ${FEEDER_FUZZ_API_SOURCES}
  INCLUDES ${FEEDER_API_DIR}/include ${FEEDER_API_DIR}/src
  FLAGS ${FEEDER_FUZZ_SPDLOG_FLAGS}
  LIBS -lspdlog -lfmt
  DEPENDS ${FEEDER_FUZZ_API_HEADERS} ${PROJECT_SOURCE_DIR}/tests/gateway/api/fake_service.hpp
          ${CMAKE_CURRENT_SOURCE_DIR}/api_input.hpp
  SECONDS 10)

# WebSocket frames a client sends on /api/v1/stream, read by Beast's websocket stream with the session's settings
# (the gateway drops client messages unread: Beast's frame parser is the only code that parses them). Header-only
# Beast and Asio, one TU, no gateway sources.
feeder_fuzz_target(fuzz_ws_frames
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_ws_frames.cpp
  LIBS -lpthread
  SECONDS 10)
