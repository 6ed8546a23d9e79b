# The host board: the hardware interface (feeder/board/hal.hpp) over plain data a simulation fills
# and reads, so that the chip's main loop runs on the host (feeder-sitl, feeder-pil, the tests).
# Host code, not firmware: it may allocate and throw.
add_library(feeder_board_host STATIC ${CMAKE_CURRENT_SOURCE_DIR}/hal_host.cpp)
target_include_directories(feeder_board_host PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# feeder_boot: the bootloader library itself (boot decision, Updater, its register bank) runs the
# host units' update mode, never a second copy of the protocol
target_link_libraries(feeder_board_host PUBLIC feeder_board_firmware feeder_boot)
