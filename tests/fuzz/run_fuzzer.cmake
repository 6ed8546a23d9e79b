# Runs one libFuzzer binary from an emptied corpus folder; fails the test on any crash or invariant.
# cmake -DFUZZER=<exe> -DCORPUS=<dir> -DARTIFACTS=<dir> -DFUZZ_ARGS=<list> [-DSEEDS=<dirs>] -P run_fuzzer.cmake
# SEEDS: folders of the tree read as well (libFuzzer writes new inputs only to the first folder, CORPUS).
if(NOT EXISTS "${FUZZER}")
  message(FATAL_ERROR "fuzzer not built: ${FUZZER} (build the fuzz_targets target)")
endif()
file(REMOVE_RECURSE "${CORPUS}")
file(MAKE_DIRECTORY "${CORPUS}" "${ARTIFACTS}")
set(seed_dirs)
foreach(d IN LISTS SEEDS)
  if(IS_DIRECTORY "${d}")
    list(APPEND seed_dirs "${d}")
  endif()
endforeach()
execute_process(
  COMMAND "${FUZZER}" ${FUZZ_ARGS} -print_final_stats=1 "-artifact_prefix=${ARTIFACTS}/" "${CORPUS}" ${seed_dirs}
  RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${FUZZER} failed (${rc}); crash input in ${ARTIFACTS}/")
endif()
