# The driver is tested against a fake stage executable, so these tests need none of the real
# stages. The fake is linked under every stage name by the tests themselves (symlinks).
add_executable(ct2dem_fake_stage fake_stage.cc)
target_link_libraries(ct2dem_fake_stage PRIVATE ct2dem_core ct2dem_warnings)
set_target_properties(ct2dem_fake_stage PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

ct2dem_add_test(NAME pipeline_tests
  SOURCES driver_test.cc
  LIBS ct2dem_pipeline
  LABELS unit)
add_dependencies(pipeline_tests ct2dem_fake_stage)
target_compile_definitions(pipeline_tests PRIVATE
                           CT2DEM_FAKE_STAGE="$<TARGET_FILE:ct2dem_fake_stage>")
add_dependencies(pipeline_tests ct2dem)  # the command-line error test runs the executable
