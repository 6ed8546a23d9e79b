# Host simulation: the plant (scenario loader, motion, feeder, scale, IMU) and the feeder-sim tool.
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
file(GLOB FEEDER_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(FILTER FEEDER_SIM_SOURCES EXCLUDE REGEX ".*/main_.*\\.cpp$")
add_library(feeder_sim STATIC ${FEEDER_SIM_SOURCES})
target_include_directories(feeder_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_sim PUBLIC feeder_core feeder_calib feeder_commission feeder_board_host nlohmann_json::nlohmann_json)

add_executable(feeder-sim ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_sim.cpp)
target_link_libraries(feeder-sim PRIVATE feeder_sim CLI11::CLI11)

# feeder-sitl: several simulated dispensers answering Modbus RTU on one pseudo-terminal
add_executable(feeder-sitl ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_sitl.cpp)
target_link_libraries(feeder-sitl PRIVATE feeder_board_host feeder_sim CLI11::CLI11)

# feeder-pil: the firmware image under QEMU as one dispenser on a line, its plant on the host
add_executable(feeder-pil ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_pil.cpp)
target_link_libraries(feeder-pil PRIVATE feeder_board_host feeder_sim CLI11::CLI11)

# feeder-host-image: application images for the SITL units' slot (the updates a test rolls out)
add_executable(feeder-host-image ${CMAKE_CURRENT_SOURCE_DIR}/src/main_feeder_host_image.cpp)
target_link_libraries(feeder-host-image PRIVATE feeder_board_host CLI11::CLI11)
