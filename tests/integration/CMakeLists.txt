# Integration tests: the real executables.
set(ct2dem_all_stages TRUE)
foreach(stage IN ITEMS imaging shape packing dem pipeline)
  if(NOT stage IN_LIST CT2DEM_STAGES)
    set(ct2dem_all_stages FALSE)
  endif()
endforeach()
if(ct2dem_all_stages)
  # Every known bad input: non-zero exit, a message naming the stage, no output left.
  add_test(NAME bad_inputs
           COMMAND ${CMAKE_SOURCE_DIR}/scripts/bad_inputs.sh ${CMAKE_BINARY_DIR}/bin
                   ${CMAKE_BINARY_DIR}/bad_inputs_work)
  set_tests_properties(bad_inputs PROPERTIES LABELS integration TIMEOUT 600)
endif()
