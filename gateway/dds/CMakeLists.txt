# DDS layer of the gateway: C types from the generated feeder.idl (idlc) and a small C++ wrapper over Cyclone DDS.
find_package(CycloneDDS REQUIRED)

# feeder.idl is an output of protocol/'s custom command, so idlc runs on it where it is made. The
# file-level dependency alone does not order the two across directories (Makefile generators do not
# see another directory's custom command), so the generate targets are ordered explicitly as well.
set(FEEDER_DDS_IDL ${FEEDER_PROTOCOL_OUT}/feeder.idl)
set_source_files_properties(${FEEDER_DDS_IDL} PROPERTIES GENERATED TRUE)
# DEFAULT_EXTENSIBILITY only applies to types without an annotation; the generator annotates every
# topic, so this is the fallback for a future type that forgets to.
idlc_generate(TARGET feeder_dds_types FILES ${FEEDER_DDS_IDL} DEFAULT_EXTENSIBILITY appendable)
add_dependencies(feeder_dds_types_generate feeder_protocol_generate)

file(GLOB FEEDER_DDS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(feeder_dds STATIC ${FEEDER_DDS_SOURCES})
# PRIVATE: the generated feeder.c is an interface source of feeder_dds_types and must be compiled
# once, here; consumers only need its header (feeder.h, beside it in this binary directory).
target_link_libraries(feeder_dds PRIVATE feeder_dds_types PUBLIC CycloneDDS::ddsc)
target_include_directories(feeder_dds PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include ${CMAKE_CURRENT_BINARY_DIR})
# consumers include feeder.h through the wrapper headers, so it must exist before they compile
add_dependencies(feeder_dds feeder_dds_types_generate)
