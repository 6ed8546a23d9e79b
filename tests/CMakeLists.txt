# Test tiers: unit (pure libraries), functional (tools and modules), sil (firmware + plant).
find_package(GTest REQUIRED)
include(GoogleTest)

# Test programs (and the product sources they compile in) carry line tables only: enough for
# backtraces and sanitizer reports with file:line, and g++ spends about a third less CPU on a test
# unit than with full -g (test_records.cpp 10.8 -> 7.5 CPU-s, http_server.cpp 55.7 -> 38.9), most of
# what a cold CI build spends on tests. The installed programs keep full debug information. clang
# (the asan preset) gains almost nothing from it (4.7 -> 4.4 CPU-s) and reads -g1 the same way.
add_compile_options($<$<CONFIG:RelWithDebInfo,Debug>:-g1>)

file(GLOB UNIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
add_executable(unit_tests ${UNIT_TEST_SOURCES})
target_link_libraries(unit_tests PRIVATE feeder_sim feeder_calib feeder_core feeder_boot GTest::gtest_main)
target_compile_definitions(unit_tests PRIVATE
  FEEDER_SCENARIO_DIR="${FEEDER_SCENARIO_DIR}"
  FEEDER_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  FEEDER_BENCH_OUT_DIR="${CMAKE_BINARY_DIR}")
gtest_discover_tests(unit_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

# The register table as the firmware image builds it (no names, compact array rows): its own
# executable, since RegisterInfo's layout differs from the host build's.
add_executable(firmware_table_tests ${CMAKE_CURRENT_SOURCE_DIR}/firmware_table/test_register_table_compact.cpp)
target_link_libraries(firmware_table_tests PRIVATE feeder_protocol GTest::gtest_main)
target_compile_definitions(firmware_table_tests PRIVATE FEEDER_PROTO_NO_NAMES)
gtest_discover_tests(firmware_table_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

# Functional and system tests. Every program they start is named here, unconditionally: a missing
# target stops the configuration ("No target feeder-sitl") instead of the tests that need it vanishing.
file(GLOB FUNCTIONAL_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/functional/*.cpp)
add_executable(functional_tests ${FUNCTIONAL_TEST_SOURCES})
target_link_libraries(functional_tests PRIVATE feeder_sim feeder_calib feeder_core feeder_protocol feeder_dds feeder_bus feeder_bus_dds
                      feeder_service feeder_commission
                      GTest::gtest_main)
# The QEMU image exists only in a cross build; without one, the PIL tests (label sil) fail saying so.
if(FEEDER_CROSS)
  set(_feeder_pil_elf ${FEEDER_ARM_PIL_ELF})
  set(_feeder_fw_elf ${FEEDER_ARM_ELF})
  set(_feeder_boot_elf ${FEEDER_ARM_BOOT_ELF})
else()
  set(_feeder_pil_elf "")
  set(_feeder_fw_elf "")
  set(_feeder_boot_elf "")
endif()
target_compile_definitions(functional_tests PRIVATE
  FEEDER_SCENARIO_DIR="${FEEDER_SCENARIO_DIR}"
  FEEDER_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  FEEDER_BENCH_DIR="${PROJECT_SOURCE_DIR}/docs/bench"
  FEEDER_SIM_EXE="$<TARGET_FILE:feeder-sim>"
  FEEDER_SITL_EXE="$<TARGET_FILE:feeder-sitl>"
  FEEDER_BRIDGE_EXE="$<TARGET_FILE:feeder-bridge>"
  FEEDER_GATEWAY_EXE="$<TARGET_FILE:feeder-gateway>"
  FEEDER_PIL_EXE="$<TARGET_FILE:feeder-pil>"
  FEEDER_FW_PIL_ELF="${_feeder_pil_elf}"
  FEEDER_FW_ELF="${_feeder_fw_elf}"
  FEEDER_BOOT_ELF="${_feeder_boot_elf}"
  FEEDER_BENCH_OUT_DIR="${CMAKE_BINARY_DIR}"
  FEEDER_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config"
  FEEDER_DDS_LOOPBACK_XML="${CMAKE_CURRENT_SOURCE_DIR}/data/cyclonedds-loopback.xml")
add_dependencies(functional_tests feeder-sim feeder-sitl feeder-bridge feeder-gateway feeder-pil)
# functional/test_webhooks.cpp checks the gateway's signatures as a receiver would, with libsodium itself
find_package(PkgConfig REQUIRED)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)
target_link_libraries(functional_tests PRIVATE PkgConfig::SODIUM)
gtest_discover_tests(functional_tests TEST_FILTER "-FaultSoak.*:Pil.*:Soak.*:Week.*" PROPERTIES LABELS functional
                     DISCOVERY_TIMEOUT 60)
# functional/test_soak.cpp bounded (a few kills of each kind, about 90 s); `make soak` runs it with 100 of each.
gtest_discover_tests(functional_tests TEST_FILTER "Soak.*" PROPERTIES LABELS functional TIMEOUT 400 DISCOVERY_TIMEOUT 60)
# functional/test_week.cpp (Week.*, 7 farm days, about 20 min) is not a ctest: `make week` runs it.
# functional/test_fault_soak.cpp: 1,000 doses through faults and bridge kills, ~4 min of wall time.
# Its own discovery call only for the longer timeout; it runs in every `make test`.
gtest_discover_tests(functional_tests TEST_FILTER "FaultSoak.*" PROPERTIES LABELS functional TIMEOUT 900
                     DISCOVERY_TIMEOUT 60)
# The image in the loop (functional/test_pil.cpp): QEMU runs feeder-fw-pil against the host plant
# (feeder-pil); real time, a minute or two per test.
gtest_discover_tests(functional_tests TEST_FILTER "Pil.*" PROPERTIES LABELS sil TIMEOUT 600 DISCOVERY_TIMEOUT 60)

# Both images: the board's (feeder-fw) and the QEMU variant's (feeder-fw-pil). Without a cross build
# they fail saying so (the asan preset, host only, leaves them out by name).
if(FEEDER_CROSS)
  add_dependencies(functional_tests firmware_arm)
  # the board's image is the application after the bootloader: its slot, pages 9..47 (39,936 B
  # with the 256 B header; docs/firmware-update.md)
  add_test(NAME firmware_arm_elf
    COMMAND ${CMAKE_COMMAND} -E env FLASH_BUDGET=39936 ${CMAKE_CURRENT_SOURCE_DIR}/arm/check_elf.sh ${FEEDER_ARM_ELF})
  add_test(NAME firmware_arm_elf_pil
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/arm/check_elf.sh ${FEEDER_ARM_PIL_ELF})
  # the bootloader: its 8 KB (pages 0..7, docs/firmware-update.md), the same forbidden symbols
  add_test(NAME firmware_arm_elf_boot
    COMMAND ${CMAKE_COMMAND} -E env FLASH_BUDGET=8192 ${CMAKE_CURRENT_SOURCE_DIR}/arm/check_elf.sh ${FEEDER_ARM_BOOT_ELF})
else()
  foreach(_elf firmware_arm_elf firmware_arm_elf_pil firmware_arm_elf_boot)
    add_test(NAME ${_elf} COMMAND ${CMAKE_COMMAND} -E echo
      "${_elf}: cannot run, no firmware image: configure with -DFEEDER_CROSS=ON (arm-none-eabi toolchain)")
    set_tests_properties(${_elf} PROPERTIES FAIL_REGULAR_EXPRESSION "cannot run")
  endforeach()
endif()
set_tests_properties(firmware_arm_elf firmware_arm_elf_pil firmware_arm_elf_boot PROPERTIES LABELS unit)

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

add_subdirectory(gateway)

# Browser test of the dashboard against the whole system (cmake/e2e.cmake).
include(${CMAKE_SOURCE_DIR}/cmake/e2e.cmake)
target_link_libraries(unit_tests PRIVATE feeder_board_firmware feeder_board_host)

# The project's copies of the rig's scenario files stay byte-identical to the published ones.
add_test(NAME scenario_copies_identical
  COMMAND ${CMAKE_COMMAND} -DPROJECT_DIR=${CMAKE_SOURCE_DIR}/scenarios
          -DPUBLISHED_DIR=${CMAKE_SOURCE_DIR}/../shared/scenarios -P ${CMAKE_SOURCE_DIR}/scenarios/check_copies.cmake)
set_tests_properties(scenario_copies_identical PROPERTIES LABELS unit)

# The committed benchmark figures (docs/bench/) are what the current code computes: the cheap, seeded
# benchmarks rerun and compared figure by figure (scripts/bench_check.py; `make bench-regen` rewrites them).
# Table 4 on random-sea takes minutes of CPU: `make bench-check` checks it with everything else.
find_package(Python3 REQUIRED COMPONENTS Interpreter)
foreach(_bench estimator table4-paper-lab table4-unseen-paper-lab commission)
  add_test(NAME bench_files_${_bench}
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/scripts/bench_check.py --build ${CMAKE_BINARY_DIR}
            --scenarios ${FEEDER_SCENARIO_DIR} --only ${_bench})
  set_tests_properties(bench_files_${_bench} PROPERTIES LABELS bench TIMEOUT 900)
endforeach()
add_test(NAME bench_files_checker_catches_a_stale_file
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/scripts/bench_check.py --self-test)
set_tests_properties(bench_files_checker_catches_a_stale_file PROPERTIES LABELS bench)

# Habits: every C++ file laid out by .clang-format, and clang-tidy (.clang-tidy) clean on every project unit of
# this build (it reads compile_commands.json and the generated headers, so it runs after the build).
add_test(NAME lint_format COMMAND ${CMAKE_SOURCE_DIR}/scripts/check-format.sh)
add_test(NAME lint_tidy COMMAND ${CMAKE_SOURCE_DIR}/scripts/check-tidy.sh ${CMAKE_BINARY_DIR} 2)
set_tests_properties(lint_format lint_tidy PROPERTIES LABELS lint TIMEOUT 1800)
# clang-tidy is CPU work of several minutes; started first, it runs beside the system tests, which mostly wait.
set_tests_properties(lint_tidy PROPERTIES COST 10000)

# feeder-loadgen on DDS (functional/loadgen): a small program of its own, so the scale bench's tool is checked
# without rebuilding functional_tests.
add_executable(loadgen_functional_tests ${CMAKE_CURRENT_SOURCE_DIR}/functional/loadgen/test_loadgen_dds.cpp)
target_link_libraries(loadgen_functional_tests PRIVATE feeder_loadgen feeder_dds feeder_protocol GTest::gtest_main)
target_compile_definitions(loadgen_functional_tests PRIVATE
  FEEDER_LOADGEN_EXE="$<TARGET_FILE:feeder-loadgen>"
  FEEDER_DDS_LOOPBACK_XML="${CMAKE_CURRENT_SOURCE_DIR}/data/cyclonedds-loopback.xml")
add_dependencies(loadgen_functional_tests feeder-loadgen)
gtest_discover_tests(loadgen_functional_tests PROPERTIES LABELS functional DISCOVERY_TIMEOUT 60)
