# Generates the register table, configuration image, gateway codec and topic structs, DDS IDL and mappings, and register map from the one schema, at build time.
find_package(Python3 REQUIRED COMPONENTS Interpreter)

set(FEEDER_PROTOCOL_SCHEMA ${CMAKE_CURRENT_SOURCE_DIR}/feeder-registers.json)
set(FEEDER_PROTOCOL_GENERATOR ${CMAKE_CURRENT_SOURCE_DIR}/generate.py)
set(FEEDER_PROTOCOL_OUT ${CMAKE_BINARY_DIR}/generated/protocol)
# Exposed to the tests (and later the gateway) without reaching into this folder.
set(FEEDER_PROTOCOL_SCHEMA ${FEEDER_PROTOCOL_SCHEMA} CACHE INTERNAL "")
set(FEEDER_PROTOCOL_GENERATOR ${FEEDER_PROTOCOL_GENERATOR} CACHE INTERNAL "")
set(FEEDER_PROTOCOL_OUT ${FEEDER_PROTOCOL_OUT} CACHE INTERNAL "")
# find_package results are directory-scoped; the generator tests run the same interpreter.
set(FEEDER_PYTHON ${Python3_EXECUTABLE} CACHE INTERNAL "")

set(FEEDER_PROTOCOL_OUTPUTS
  ${FEEDER_PROTOCOL_OUT}/feeder/proto/registers.hpp
  ${FEEDER_PROTOCOL_OUT}/feeder/proto/codec.hpp
  ${FEEDER_PROTOCOL_OUT}/feeder/proto/config_image.hpp
  ${FEEDER_PROTOCOL_OUT}/feeder/bus/messages.hpp
  ${FEEDER_PROTOCOL_OUT}/feeder/dds/topic_map.hpp
  ${FEEDER_PROTOCOL_OUT}/feeder.idl
  ${FEEDER_PROTOCOL_OUT}/register-map.md)

add_custom_command(
  OUTPUT ${FEEDER_PROTOCOL_OUTPUTS}
  COMMAND ${Python3_EXECUTABLE} ${FEEDER_PROTOCOL_GENERATOR}
          --schema ${FEEDER_PROTOCOL_SCHEMA} --out ${FEEDER_PROTOCOL_OUT}
  DEPENDS ${FEEDER_PROTOCOL_SCHEMA} ${FEEDER_PROTOCOL_GENERATOR}
  COMMENT "Generating the Modbus register table, codec, configuration image, IDL, topic structs and their DDS mappings, and the register map from feeder-registers.json"
  VERBATIM)
add_custom_target(feeder_protocol_generate DEPENDS ${FEEDER_PROTOCOL_OUTPUTS})

# Header-only: include as "feeder/proto/registers.hpp" (freestanding, firmware and host),
# "feeder/proto/config_image.hpp" (freestanding, with the firmware core's feeder/app.hpp),
# "feeder/proto/codec.hpp" and "feeder/bus/messages.hpp" (host), "feeder/dds/topic_map.hpp" (host,
# with feeder_dds for feeder.h). The dependency makes the headers exist before a dependent compiles.
add_library(feeder_protocol INTERFACE)
target_include_directories(feeder_protocol INTERFACE ${FEEDER_PROTOCOL_OUT})
add_dependencies(feeder_protocol feeder_protocol_generate)

# The IDL must stay compilable by Cyclone DDS's idlc (catches keywords used as field names, bad
# annotations). idlc comes with deploy/install-deps.sh (cyclonedds-tools); the gateway's DDS
# types are generated from the same file, so a missing idlc already stops the build there.
find_program(FEEDER_IDLC idlc REQUIRED)
if(FEEDER_TESTS)
  add_test(NAME protocol_idl_compiles
    COMMAND ${CMAKE_COMMAND} -E chdir ${FEEDER_PROTOCOL_OUT}
            ${FEEDER_IDLC} -l c -o ${CMAKE_CURRENT_BINARY_DIR}/idlc-check ${FEEDER_PROTOCOL_OUT}/feeder.idl)
  set_tests_properties(protocol_idl_compiles PROPERTIES LABELS unit)
  file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/idlc-check)
endif()
