# Hardware-independent driver logic of the STM32F103 board (flash journal, HX711, BNO055) and the
# board-independent firmware (main loop over feeder/board/hal.hpp, the PIL link), host-testable.
# The register-level code (chip/, pil/) is built by the arm project only (firmware/arm).
file(GLOB FEEDER_BOARD_LOGIC_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/../common/src/*.cpp)
add_library(feeder_board_logic STATIC ${FEEDER_BOARD_LOGIC_SOURCES})
target_include_directories(feeder_board_logic PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                           ${CMAKE_CURRENT_SOURCE_DIR}/../common/include)
# The same rules as the core: this code runs on the chip unchanged.
target_compile_options(feeder_board_logic PRIVATE ${FEEDER_CORE_FLAGS})
# The journal adapter implements feeder::JournalStore from the core.
target_link_libraries(feeder_board_logic PUBLIC feeder_core)
