# Gateway tests: one executable per gateway folder (tests/gateway/<part>/*.cpp -> gateway_<part>_tests),
# linked against that folder's library feeder_<part>, so one part can be built and tested alone.
foreach(part time farm planner store api service ctl bus loadgen)
  file(GLOB GW_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/*.cpp)
  if(GW_TEST_SOURCES)
    add_executable(gateway_${part}_tests ${GW_TEST_SOURCES})
    target_link_libraries(gateway_${part}_tests PRIVATE feeder_${part} GTest::gtest_main GTest::gmock)
    target_compile_definitions(gateway_${part}_tests PRIVATE
      FEEDER_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
      FEEDER_TEST_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data"
      FEEDER_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
    gtest_discover_tests(gateway_${part}_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)
  endif()
  if(part STREQUAL "service")
    # test_firmware_rollout.cpp: the firmware client against a host unit's real bootloader, no socket
    target_link_libraries(gateway_service_tests PRIVATE feeder_board_host)
  endif()
endforeach()
