# The bootloader's logic (boot decision, update transfer, its register bank): freestanding, no
# register of the chip touched, so the host tests run it over the RAM flash model.
file(GLOB FEEDER_BOOT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_boot STATIC ${FEEDER_BOOT_SOURCES})
target_include_directories(feeder_boot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_options(feeder_boot PRIVATE ${FEEDER_CORE_FLAGS})
# FlashDevice (the journal's flash interface) and the RTU slave's RegisterBank; the generated
# register table for the update registers' addresses.
target_link_libraries(feeder_boot PUBLIC feeder_board_drivers feeder_core)
