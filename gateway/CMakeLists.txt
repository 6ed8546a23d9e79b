# Gateway side: host libraries and services. Calibration fitting lives here because the
# gateway runs calibration jobs for the dispensers; feeder-sim reuses it.
add_subdirectory(calib)
# Cyclone DDS: topics of the Modbus-to-DDS bridge, typed writers and readers with the QoS per topic.
add_subdirectory(dds)
# The RS-485 side: Modbus RTU master and the exactly-once dose bridge (feeder-bridge).
add_subdirectory(bus)
# The gateway service (issue 5), one job per folder. Each folder is added once it exists, so a
# folder under construction does not break the others.
foreach(part farm planner store api service ctl)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
