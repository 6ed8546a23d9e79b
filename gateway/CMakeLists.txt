# Gateway side: host libraries and services. Calibration fitting lives here because the
# gateway runs calibration jobs for the dispensers; feeder-sim reuses it.
add_subdirectory(calib)
# Commissioning analysis and procedure (the gateway's jobs; the simulator's harness reuses the analysis).
add_subdirectory(commission)
# Cyclone DDS: topics of the Modbus-to-DDS bridge, typed writers and readers with the QoS per topic.
add_subdirectory(dds)
# The RS-485 side: Modbus RTU master and the exactly-once dose bridge (feeder-bridge).
add_subdirectory(bus)
# The gateway service, one job per folder: the time vocabulary, the farm model, the planner, the
# history store, the HTTP API, the core that runs them, and feederctl.
foreach(part time farm planner store api service ctl)
  add_subdirectory(${part})
endforeach()
# feeder-loadgen: the load of a farm at scale (stand-in bridges, stream clients), for make bench-scale.
add_subdirectory(loadgen)
