# Cross build of the firmware image for the STM32F103C8: core library + startup + main -> feeder-fw.elf/.bin/.hex.
cmake_minimum_required(VERSION 3.25)
project(feeder_fw_arm LANGUAGES C CXX)

if(NOT CMAKE_CROSSCOMPILING)
  message(FATAL_ERROR "firmware/arm must be configured with -DCMAKE_TOOLCHAIN_FILE=toolchain-arm-none-eabi.cmake")
endif()

# Repository root, passed down by the top-level ExternalProject_Add; the default lets the
# project also be configured on its own from a checkout.
set(FEEDER_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../.." CACHE PATH "Root of the shrimp_feeder repository")
get_filename_component(FEEDER_ROOT "${FEEDER_ROOT}" ABSOLUTE)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE MinSizeRel CACHE STRING "" FORCE)
endif()

add_compile_options(-Wall -Wextra)

# Same list and flags as the host build; the glob (CONFIGURE_DEPENDS) is re-checked on every
# build, so core files added by others are picked up without touching this file.
include(${FEEDER_ROOT}/firmware/core/sources.cmake)

add_library(feeder_core STATIC ${FEEDER_CORE_SOURCES})
target_include_directories(feeder_core PUBLIC ${FEEDER_ROOT}/firmware/core/include)
# Generated register table (feeder/proto/registers.hpp), written by the host build's
# feeder_protocol_generate into its build tree and passed down by ExternalProject_Add.
set(FEEDER_GENERATED_DIR "" CACHE PATH "Folder holding feeder/proto/registers.hpp (host build's generated/protocol)")
if(NOT EXISTS "${FEEDER_GENERATED_DIR}/feeder/proto/registers.hpp")
  message(FATAL_ERROR "FEEDER_GENERATED_DIR='${FEEDER_GENERATED_DIR}' has no feeder/proto/registers.hpp: "
                      "configure the top-level project (it generates the header and passes the folder)")
endif()
target_include_directories(feeder_core PUBLIC ${FEEDER_GENERATED_DIR})
target_compile_options(feeder_core PRIVATE ${FEEDER_CORE_FLAGS})

set(FEEDER_LINKER_SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/stm32f103c8.ld)
set(FEEDER_MAP_FILE ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.map)

add_executable(feeder-fw
  ${CMAKE_CURRENT_SOURCE_DIR}/startup_stm32f103.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/main_core_image.cpp)
set_target_properties(feeder-fw PROPERTIES
  SUFFIX ".elf"
  LINK_DEPENDS ${FEEDER_LINKER_SCRIPT})
# The image code obeys the core's rules too (no silent float -> double in particular).
target_compile_options(feeder-fw PRIVATE ${FEEDER_CORE_FLAGS})
target_link_libraries(feeder-fw PRIVATE feeder_core m)
target_link_options(feeder-fw PRIVATE
  -T${FEEDER_LINKER_SCRIPT}
  -Wl,-Map=${FEEDER_MAP_FILE},--cref
  -Wl,--print-memory-usage)

add_custom_command(TARGET feeder-fw POST_BUILD
  COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:feeder-fw> ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.bin
  COMMAND ${CMAKE_OBJCOPY} -O ihex $<TARGET_FILE:feeder-fw> ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.hex
  COMMAND ${CMAKE_SIZE} --format=berkeley $<TARGET_FILE:feeder-fw>
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.bin ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.hex ${FEEDER_MAP_FILE}
  COMMENT "feeder-fw: writing .bin/.hex, size report"
  VERBATIM)
