# Chip-independent device drivers (flash journal and its RAM stand-in, HX711, BNO055): they talk to
# the hardware through small interfaces, touch no register, and are tested on the host.
file(GLOB FEEDER_BOARD_DRIVERS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_board_drivers STATIC ${FEEDER_BOARD_DRIVERS_SOURCES})
target_include_directories(feeder_board_drivers PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The same rules as the core: this code runs on the chip unchanged.
target_compile_options(feeder_board_drivers PRIVATE ${FEEDER_CORE_FLAGS})
# The journal adapter implements feeder::JournalStore from the core.
target_link_libraries(feeder_board_drivers PUBLIC feeder_core)
