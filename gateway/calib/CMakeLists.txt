# Calibration fits (genetic algorithm, Ceres least squares), plant identification, fuzzy training.
find_package(Ceres REQUIRED)
find_package(nlohmann_json REQUIRED)
file(GLOB FEEDER_CALIB_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_calib STATIC ${FEEDER_CALIB_SOURCES})
target_include_directories(feeder_calib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(feeder_calib PUBLIC feeder_core Ceres::ceres nlohmann_json::nlohmann_json)
