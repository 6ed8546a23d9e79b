# Browser test of the dashboard against the whole system (tests/e2e/run_e2e.sh): two feeder-sitl
# lines, two feeder-bridge --dds, feeder-gateway serving a dashboard built into the build folder,
# and web/tests/e2e.mjs in Debian's chromium. Included at the end of tests/CMakeLists.txt:
#   include(${CMAKE_SOURCE_DIR}/cmake/e2e.cmake)
#
# Needs node, npm and /usr/bin/chromium (deploy/install-deps.sh: nodejs npm chromium). Without
# them the test is still registered, and fails saying what to install: a browser test that cannot
# run must not look like a pass. Screenshots stay in <build>/e2e-shots, logs in <build>/e2e-run.
#
# `cmake --build <build> --target web-dist` builds the dashboard alone into <build>/web/dist (the
# demo uses the same script); it is not part of `all`, since npm ci may need the network.

set(FEEDER_E2E_SCRIPT ${CMAKE_SOURCE_DIR}/tests/e2e/run_e2e.sh)
find_program(FEEDER_NODE node)
find_program(FEEDER_NPM npm)
set(FEEDER_CHROMIUM /usr/bin/chromium CACHE FILEPATH "browser of the dashboard's browser test")

if(FEEDER_NODE AND FEEDER_NPM)
  add_custom_target(web-dist
    COMMAND ${CMAKE_SOURCE_DIR}/tests/e2e/build_web.sh ${CMAKE_SOURCE_DIR}/web ${CMAKE_BINARY_DIR}/web
    COMMENT "Dashboard: npm ci and vite build into ${CMAKE_BINARY_DIR}/web/dist"
    USES_TERMINAL VERBATIM)
endif()

set(_missing "")
if(NOT FEEDER_NODE)
  list(APPEND _missing "node (nodejs)")
endif()
if(NOT FEEDER_NPM)
  list(APPEND _missing "npm")
endif()
if(NOT EXISTS ${FEEDER_CHROMIUM})
  list(APPEND _missing "${FEEDER_CHROMIUM} (chromium)")
endif()
if(_missing)
  list(JOIN _missing ", " _missing)
  message(STATUS "e2e_dashboard: ${_missing} missing; the test is registered to fail until they are installed")
  add_test(NAME e2e_dashboard
    COMMAND ${CMAKE_COMMAND} -E echo
      "e2e_dashboard: cannot run, missing ${_missing}: run deploy/install-deps.sh (packages nodejs npm chromium), then reconfigure")
  # the echo succeeds: the regex turns it into the failure it is
  set_tests_properties(e2e_dashboard PROPERTIES LABELS functional FAIL_REGULAR_EXPRESSION "cannot run")
else()
  add_test(NAME e2e_dashboard
    COMMAND ${FEEDER_E2E_SCRIPT}
      --source ${CMAKE_SOURCE_DIR}
      --build ${CMAKE_BINARY_DIR}
      --scenarios ${FEEDER_SCENARIO_DIR}
      --sitl $<TARGET_FILE:feeder-sitl>
      --bridge $<TARGET_FILE:feeder-bridge>
      --gateway $<TARGET_FILE:feeder-gateway>)
  # Real-time doses and a browser on 2 cores: not beside the other system tests (GatewayDay,
  # FaultSoak), whose timing it would disturb and which would disturb its own.
  set_tests_properties(e2e_dashboard PROPERTIES
    LABELS functional
    TIMEOUT 600
    RUN_SERIAL TRUE
    ENVIRONMENT "FEEDER_CHROMIUM=${FEEDER_CHROMIUM}")
endif()

# The dashboard's message catalogue (web/src/i18n): every language complete, no English left in a
# translation, every key used exists, no literal text on the screen (web/tests/i18n-check.mjs). Node only,
# no browser: a unit test.
if(FEEDER_NODE)
  add_test(NAME web_i18n_catalogue COMMAND ${FEEDER_NODE} ${CMAKE_SOURCE_DIR}/web/tests/i18n-check.mjs ${CMAKE_SOURCE_DIR}/web)
  set_tests_properties(web_i18n_catalogue PROPERTIES LABELS unit)
else()
  add_test(NAME web_i18n_catalogue COMMAND ${CMAKE_COMMAND} -E echo "web_i18n_catalogue: cannot run, node not found: install nodejs (deploy/install-deps.sh)")
  set_tests_properties(web_i18n_catalogue PROPERTIES LABELS unit FAIL_REGULAR_EXPRESSION "cannot run")
endif()
