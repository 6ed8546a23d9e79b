# Test tiers: unit (pure libraries), functional (tools and modules), sil (firmware + plant).
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB UNIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
add_executable(unit_tests ${UNIT_TEST_SOURCES})
target_link_libraries(unit_tests PRIVATE feeder_sim feeder_calib feeder_core GTest::gtest_main)
target_compile_definitions(unit_tests PRIVATE
  FEEDER_SCENARIO_DIR="${FEEDER_SCENARIO_DIR}"
  FEEDER_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
gtest_discover_tests(unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

file(GLOB FUNCTIONAL_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/functional/*.cpp)
if(NOT TARGET feeder-sitl)
  list(FILTER FUNCTIONAL_TEST_SOURCES EXCLUDE REGEX ".*/test_mbpoll\\.cpp$")
endif()
if(FUNCTIONAL_TEST_SOURCES)
  add_executable(functional_tests ${FUNCTIONAL_TEST_SOURCES})
  target_link_libraries(functional_tests PRIVATE feeder_sim feeder_calib feeder_core GTest::gtest_main)
  target_compile_definitions(functional_tests PRIVATE
    FEEDER_SCENARIO_DIR="${FEEDER_SCENARIO_DIR}"
    FEEDER_SIM_EXE="$<TARGET_FILE:feeder-sim>"
    FEEDER_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  add_dependencies(functional_tests feeder-sim)
  if(TARGET feeder-sitl)
    target_link_libraries(functional_tests PRIVATE feeder_protocol)
    target_compile_definitions(functional_tests PRIVATE FEEDER_SITL_EXE="$<TARGET_FILE:feeder-sitl>")
    add_dependencies(functional_tests feeder-sitl)
  endif()
  gtest_discover_tests(functional_tests TEST_FILTER "-FaultSoak.*:Pil.*" PROPERTIES LABELS functional DISCOVERY_TIMEOUT 60)
  # functional/test_fault_soak.cpp: 1,000 doses through faults and bridge kills, ~4 min of wall time.
  # Its own discovery call only for the longer timeout; it runs in every `make test`.
  gtest_discover_tests(functional_tests TEST_FILTER "FaultSoak.*" PROPERTIES LABELS functional TIMEOUT 900
                       DISCOVERY_TIMEOUT 60)
endif()

if(FEEDER_CROSS)
  # Both images: the board's (feeder-fw) and the QEMU variant's (feeder-fw-pil).
  add_test(NAME firmware_arm_elf
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/arm/check_elf.sh ${FEEDER_ARM_ELF})
  add_test(NAME firmware_arm_elf_pil
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/arm/check_elf.sh ${FEEDER_ARM_PIL_ELF})
  set_tests_properties(firmware_arm_elf firmware_arm_elf_pil PROPERTIES LABELS unit)
  # The image in the loop (functional/test_pil.cpp): QEMU runs feeder-fw-pil against the host
  # plant (feeder-pil); real time, a minute or two per test.
  if(TARGET functional_tests AND TARGET feeder-pil)
    target_compile_definitions(functional_tests PRIVATE
      FEEDER_PIL_EXE="$<TARGET_FILE:feeder-pil>"
      FEEDER_FW_PIL_ELF="${FEEDER_ARM_PIL_ELF}"
      FEEDER_BENCH_OUT_DIR="${CMAKE_BINARY_DIR}")
    add_dependencies(functional_tests feeder-pil firmware_arm)
    gtest_discover_tests(functional_tests TEST_FILTER "Pil.*" PROPERTIES LABELS sil TIMEOUT 600
                         DISCOVERY_TIMEOUT 60)
  endif()
endif()

# fuzzylite (Debian libfuzzylite-dev) for the Fuzzy-P equivalence test.
find_package(PkgConfig REQUIRED)
pkg_check_modules(FUZZYLITE REQUIRED IMPORTED_TARGET fuzzylite)
target_link_libraries(unit_tests PRIVATE PkgConfig::FUZZYLITE)
add_subdirectory(fuzz)

# Protocol tests: the generated tables and codec against the schema they came from.
target_link_libraries(unit_tests PRIVATE feeder_protocol)
target_compile_definitions(unit_tests PRIVATE
  FEEDER_PROTOCOL_SCHEMA="${CMAKE_SOURCE_DIR}/protocol/feeder-registers.json"
  FEEDER_PROTOCOL_GENERATOR="${CMAKE_SOURCE_DIR}/protocol/generate.py"
  FEEDER_PYTHON="${FEEDER_PYTHON}")
# unit/test_protocol_one_source.cpp: the generated topic mappings need the idlc-generated feeder.h.
target_link_libraries(unit_tests PRIVATE feeder_dds)

# DDS tests: two processes on loopback with the test-only Cyclone configuration.
target_link_libraries(functional_tests PRIVATE feeder_dds)
target_compile_definitions(functional_tests PRIVATE
  FEEDER_DDS_LOOPBACK_XML="${CMAKE_CURRENT_SOURCE_DIR}/data/cyclonedds-loopback.xml")

# Bus bridge tests (functional/test_bridge.cpp): the Bridge in-process and feeder-bridge as a user runs it.
if(TARGET functional_tests AND TARGET feeder-sitl)
  target_link_libraries(functional_tests PRIVATE feeder_bus)
  target_compile_definitions(functional_tests PRIVATE FEEDER_BRIDGE_EXE="$<TARGET_FILE:feeder-bridge>")
  add_dependencies(functional_tests feeder-bridge)
endif()
add_subdirectory(gateway)

# The whole system (functional/test_gateway_day.cpp): gateway + bridges + SITL lines.
if(TARGET functional_tests AND TARGET feeder-gateway AND TARGET feeder-sitl)
  target_compile_definitions(functional_tests PRIVATE
    FEEDER_GATEWAY_EXE="$<TARGET_FILE:feeder-gateway>"
    FEEDER_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
  add_dependencies(functional_tests feeder-gateway)
endif()

# Browser test of the dashboard against the whole system (cmake/e2e.cmake).
include(${CMAKE_SOURCE_DIR}/cmake/e2e.cmake)
target_link_libraries(unit_tests PRIVATE feeder_board_logic feeder_hal_host)
