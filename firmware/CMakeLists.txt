# Firmware core (freestanding, also built for the host) and the host simulation of the plant.
include(${CMAKE_CURRENT_SOURCE_DIR}/core/sources.cmake)

add_library(feeder_core STATIC ${FEEDER_CORE_SOURCES})
target_include_directories(feeder_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/core/include)
# The same rules as on the chip: no exceptions, no RTTI, no silent float -> double.
target_compile_options(feeder_core PRIVATE ${FEEDER_CORE_FLAGS})
# The register bank includes the generated register table (feeder/proto/registers.hpp); the
# explicit dependency makes the generation run before the core's sources compile.
target_link_libraries(feeder_core PUBLIC feeder_protocol)
add_dependencies(feeder_core feeder_protocol_generate)

# The boards: chip-independent drivers, the firmware every board runs, and the host board. The
# STM32F103 board itself (board/stm32f103/) is built by the arm project only (firmware/arm).
add_subdirectory(board/drivers)
add_subdirectory(board/common)
add_subdirectory(board/host)
add_subdirectory(boot)
add_subdirectory(sim)
