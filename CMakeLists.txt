# Shrimp-pond feed dispensers: firmware core, plant simulator, gateway and tests in one build.
cmake_minimum_required(VERSION 3.25)
project(shrimp_feeder VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(FEEDER_TESTS "Build the tests" ON)
option(FEEDER_CROSS "Cross-compile the firmware for Cortex-M3 (needs arm-none-eabi-g++)" ON)
option(FEEDER_SANITIZE "Build host code with ASan and UBSan" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

if(FEEDER_SANITIZE)
  # -fno-sanitize-recover: undefined behaviour fails the test that hits it, it is not just printed.
  # -fno-sanitize=vptr: the firmware is built without RTTI (as on the chip), which the vptr check needs.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-sanitize=vptr -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined -fno-sanitize=vptr)
endif()

add_compile_options(-Wall -Wextra)

# Scenario files of the simulated rig: the project's copies in scenarios/, or set explicitly.
set(FEEDER_SCENARIO_DIR "${CMAKE_SOURCE_DIR}/scenarios" CACHE PATH "Folder of scenario JSON files")
get_filename_component(FEEDER_SCENARIO_DIR "${FEEDER_SCENARIO_DIR}" ABSOLUTE)

enable_testing()
add_subdirectory(protocol)
add_subdirectory(firmware)
add_subdirectory(gateway)

# The firmware, built again for the chip by its own toolchain in a nested build, so that the
# freestanding rules (no heap, no exceptions, no RTTI, float only) are checked on every build.
if(FEEDER_CROSS)
  include(ExternalProject)
  set(FEEDER_ARM_LAUNCHER "")
  if(CCACHE_PROGRAM)
    set(FEEDER_ARM_LAUNCHER -DCMAKE_C_COMPILER_LAUNCHER=${CCACHE_PROGRAM} -DCMAKE_CXX_COMPILER_LAUNCHER=${CCACHE_PROGRAM})
  endif()
  ExternalProject_Add(firmware_arm
    SOURCE_DIR ${CMAKE_SOURCE_DIR}/firmware/arm
    BINARY_DIR ${CMAKE_BINARY_DIR}/firmware-arm
    CMAKE_ARGS -DCMAKE_TOOLCHAIN_FILE=${CMAKE_SOURCE_DIR}/firmware/arm/toolchain-arm-none-eabi.cmake
               -DCMAKE_BUILD_TYPE=MinSizeRel
               -DFEEDER_ROOT=${CMAKE_SOURCE_DIR}
               -DFEEDER_GENERATED_DIR=${CMAKE_BINARY_DIR}/generated/protocol
               ${FEEDER_ARM_LAUNCHER}
    # the core includes the generated register table, made by the host build
    DEPENDS feeder_protocol_generate
    BUILD_ALWAYS ON
    INSTALL_COMMAND "")
  set(FEEDER_ARM_ELF ${CMAKE_BINARY_DIR}/firmware-arm/feeder-fw.elf CACHE INTERNAL "")
  set(FEEDER_ARM_PIL_ELF ${CMAKE_BINARY_DIR}/firmware-arm/feeder-fw-pil.elf CACHE INTERNAL "")
  set(FEEDER_ARM_BOOT_ELF ${CMAKE_BINARY_DIR}/firmware-arm/feeder-boot.elf CACHE INTERNAL "")
endif()

if(FEEDER_TESTS)
  add_subdirectory(tests)
endif()

# Installation: programs, dashboard, units, configuration (cmake/install.cmake, docs/deploy.md).
include(cmake/install.cmake)
