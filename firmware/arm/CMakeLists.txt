# Cross build of the firmware images for the STM32F103C8: feeder-fw (the board), feeder-fw-pil
# (the same firmware on the QEMU netduino2 board variant) and feeder-boot (the bootloader), each
# as ELF, BIN and HEX.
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

# Link-time optimisation over the whole image: the core, the drivers and the board are separate
# libraries, so without it no call crosses a library boundary inlined or specialised, and code
# only one image needs is not dropped (measured: 648 B less flash). CMake picks gcc-ar for the
# archives of LTO objects. Float code is unchanged in kind (soft-float calls, no -ffast-math),
# so the image computes what the host build computes.
# OFF only to measure what each object costs (the map attributes LTO's output to no object).
option(FEEDER_ARM_LTO "Link the firmware images with link-time optimisation" ON)
if(FEEDER_ARM_LTO)
  include(CheckIPOSupported)
  check_ipo_supported(RESULT FEEDER_ARM_LTO_OK OUTPUT FEEDER_ARM_LTO_WHY LANGUAGES CXX)
  if(NOT FEEDER_ARM_LTO_OK)
    message(FATAL_ERROR "arm-none-eabi-g++ cannot do LTO here: ${FEEDER_ARM_LTO_WHY} (or -DFEEDER_ARM_LTO=OFF)")
  endif()
  set(CMAKE_INTERPROCEDURAL_OPTIMIZATION ON)
endif()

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
# register names and units stay out of the image (see the generated header)
target_compile_definitions(feeder_core PUBLIC FEEDER_PROTO_NO_NAMES)
target_compile_options(feeder_core PRIVATE ${FEEDER_CORE_FLAGS})

# Chip-independent drivers (journal, HX711, BNO055), then the firmware every board runs: the main
# loop over the hardware interface (feeder/board/hal.hpp) and the PIL link.
set(FEEDER_BOARD ${FEEDER_ROOT}/firmware/board)
file(GLOB FEEDER_BOARD_DRIVERS_SOURCES CONFIGURE_DEPENDS ${FEEDER_BOARD}/drivers/src/*.cpp)
add_library(feeder_board_drivers STATIC ${FEEDER_BOARD_DRIVERS_SOURCES})
target_include_directories(feeder_board_drivers PUBLIC ${FEEDER_BOARD}/drivers/include)
target_compile_options(feeder_board_drivers PRIVATE ${FEEDER_CORE_FLAGS})
target_link_libraries(feeder_board_drivers PUBLIC feeder_core)
file(GLOB FEEDER_BOARD_FIRMWARE_SOURCES CONFIGURE_DEPENDS ${FEEDER_BOARD}/common/src/*.cpp)
add_library(feeder_board_firmware STATIC ${FEEDER_BOARD_FIRMWARE_SOURCES})
target_include_directories(feeder_board_firmware PUBLIC ${FEEDER_BOARD}/common/include)
target_compile_options(feeder_board_firmware PRIVATE ${FEEDER_CORE_FLAGS})
target_link_libraries(feeder_board_firmware PUBLIC feeder_board_drivers feeder_core)

set(FEEDER_LINKER_SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/stm32f103c8.ld)
# Every script INCLUDEs the common sections (stm32f103c8_sections.ld), found through -L.
set(FEEDER_LINKER_SECTIONS ${CMAKE_CURRENT_SOURCE_DIR}/stm32f103c8_sections.ld)

# The images' memcpy/memmove/memset/memcmp (mem.cpp: a fifth of newlib-nano's size): outside LTO
# and with no loop turned into a library call, so that they neither call themselves nor vanish
# before the calls LTO's code generation emits.
set(FEEDER_MEM_SOURCE ${CMAKE_CURRENT_SOURCE_DIR}/mem.cpp)
set_source_files_properties(${FEEDER_MEM_SOURCE} PROPERTIES COMPILE_OPTIONS "-fno-lto;-fno-tree-loop-distribute-patterns;-ffreestanding")

# One ELF (and its .bin, .hex, map and size report) from a linker script and its sources.
function(feeder_elf name script)
  add_executable(${name} ${CMAKE_CURRENT_SOURCE_DIR}/startup_stm32f103.cpp ${FEEDER_MEM_SOURCE} ${ARGN})
  set_target_properties(${name} PROPERTIES SUFFIX ".elf" LINK_DEPENDS "${script};${FEEDER_LINKER_SECTIONS}")
  # The image code obeys the core's rules too (no silent float -> double in particular).
  target_compile_options(${name} PRIVATE ${FEEDER_CORE_FLAGS})
  target_include_directories(${name} PRIVATE ${FEEDER_ROOT}/firmware/boot/include)
  target_link_options(${name} PRIVATE
    -L${CMAKE_CURRENT_SOURCE_DIR}
    -T${script}
    -Wl,-Map=${CMAKE_CURRENT_BINARY_DIR}/${name}.map,--cref
    -Wl,--print-memory-usage)
  add_custom_command(TARGET ${name} POST_BUILD
    COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:${name}> ${CMAKE_CURRENT_BINARY_DIR}/${name}.bin
    COMMAND ${CMAKE_OBJCOPY} -O ihex $<TARGET_FILE:${name}> ${CMAKE_CURRENT_BINARY_DIR}/${name}.hex
    COMMAND ${CMAKE_SIZE} --format=berkeley $<TARGET_FILE:${name}>
    BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/${name}.bin ${CMAKE_CURRENT_BINARY_DIR}/${name}.hex ${CMAKE_CURRENT_BINARY_DIR}/${name}.map
    COMMENT "${name}: writing .bin/.hex, size report"
    VERBATIM)
endfunction()

# One image per board variant: the same startup, main and firmware, a different hal_*.cpp.
function(feeder_image name)
  feeder_elf(${name} ${FEEDER_LINKER_SCRIPT} ${FEEDER_BOARD}/stm32f103/main.cpp ${ARGN})
  target_link_libraries(${name} PRIVATE feeder_board_firmware m)
endfunction()

file(GLOB FEEDER_CHIP_SOURCES CONFIGURE_DEPENDS ${FEEDER_BOARD}/stm32f103/chip/*.cpp)
# The board's image is the application for the bootloader's slot (docs/firmware-update.md): linked
# at 0x08002400 behind its 256 B header (firmware/arm/app_header.cpp), which scripts/fw_image.py
# completes into feeder-fw.img, the file an update sends and the one to flash at 0x08002400 beside
# feeder-boot. FEEDER_BARE_IMAGE: the board image without a bootloader, at 0x08000000 in the 48 KB
# region (a bench unit flashed by SWD only, nothing to update it over the line). (The option that
# made the slot's application an extra target, FEEDER_APP_AFTER_BOOT, is gone: a build directory
# that still caches it OFF gets this default all the same.)
option(FEEDER_BARE_IMAGE "Link feeder-fw at 0x08000000 without the bootloader (default: the application after it)" OFF)
if(FEEDER_CHIP_SOURCES AND NOT FEEDER_BARE_IMAGE)
  find_program(FEEDER_PYTHON3 python3 REQUIRED)
  feeder_elf(feeder-fw ${CMAKE_CURRENT_SOURCE_DIR}/stm32f103c8_app.ld ${FEEDER_BOARD}/stm32f103/main.cpp
             ${CMAKE_CURRENT_SOURCE_DIR}/app_header.cpp ${FEEDER_CHIP_SOURCES})
  target_link_libraries(feeder-fw PRIVATE feeder_board_firmware m)
  add_custom_command(TARGET feeder-fw POST_BUILD
    COMMAND ${FEEDER_PYTHON3} ${FEEDER_ROOT}/scripts/fw_image.py ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.bin
            ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.img
    BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/feeder-fw.img
    COMMENT "feeder-fw: header CRCs into feeder-fw.img"
    VERBATIM)
elseif(FEEDER_CHIP_SOURCES)
  feeder_image(feeder-fw ${FEEDER_CHIP_SOURCES})
endif()
# The same firmware on QEMU's netduino2 (the PIL runs): at 0x08000000, where QEMU starts it.
feeder_image(feeder-fw-pil ${FEEDER_BOARD}/stm32f103/pil/hal_pil.cpp)

# The bootloader (docs/firmware-update.md): pages 0..7, its logic from firmware/boot, the RTU
# slave from the core; it links neither the journal nor the application.
file(GLOB FEEDER_BOOT_SOURCES CONFIGURE_DEPENDS ${FEEDER_ROOT}/firmware/boot/src/*.cpp)
add_library(feeder_boot STATIC ${FEEDER_BOOT_SOURCES})
target_include_directories(feeder_boot PUBLIC ${FEEDER_ROOT}/firmware/boot/include ${FEEDER_BOARD}/drivers/include)
target_compile_options(feeder_boot PRIVATE ${FEEDER_CORE_FLAGS})
target_link_libraries(feeder_boot PUBLIC feeder_core)
feeder_elf(feeder-boot ${CMAKE_CURRENT_SOURCE_DIR}/stm32f103c8_boot.ld ${FEEDER_ROOT}/firmware/boot/arm/boot_main.cpp)
target_include_directories(feeder-boot PRIVATE ${FEEDER_BOARD}/stm32f103)
target_link_libraries(feeder-boot PRIVATE feeder_boot)
