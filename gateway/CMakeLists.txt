# Gateway side: host libraries and services. Calibration fitting lives here because the
# gateway runs calibration jobs for the dispensers; feeder-sim reuses it.
add_subdirectory(calib)
