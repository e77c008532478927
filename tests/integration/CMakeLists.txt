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

# The driver running the real stages on a tiny phantom (run, no-op rerun, option change, touch,
# kill, corruption, sharded Makefile export). One ctest entry: the cases share one phantom and
# run in order, so they are not discovered one by one.
if(ct2dem_all_stages AND TARGET ct2dem-phantom)
  add_executable(pipeline_integration_test pipeline_real_test.cc)
  target_link_libraries(pipeline_integration_test PRIVATE ct2dem_pipeline ct2dem_test_support
                        GTest::gtest GTest::gtest_main ct2dem_warnings)
  set_target_properties(pipeline_integration_test PROPERTIES
                        RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_dependencies(pipeline_integration_test ct2dem ct2dem-phantom ct2dem-imaging ct2dem-shape
                   ct2dem-packing ct2dem-dem)
  add_test(NAME pipeline_integration COMMAND pipeline_integration_test)
  set_tests_properties(pipeline_integration PROPERTIES LABELS integration TIMEOUT 900
                       ENVIRONMENT "CT2DEM_BIN_DIR=${CMAKE_BINARY_DIR}/bin")
endif()
