# The firmware every board runs (board::Firmware: journal boot, Modbus slave, control tick) and the
# PIL link, over the hardware interface (feeder/board/hal.hpp) that each board implements.
file(GLOB FEEDER_BOARD_FIRMWARE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_board_firmware STATIC ${FEEDER_BOARD_FIRMWARE_SOURCES})
target_include_directories(feeder_board_firmware PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The same rules as the core: this code runs on the chip unchanged.
target_compile_options(feeder_board_firmware PRIVATE ${FEEDER_CORE_FLAGS})
# hal.hpp hands the firmware its flash through the journal driver.
target_link_libraries(feeder_board_firmware PUBLIC feeder_board_drivers feeder_core)
