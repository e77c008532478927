# Tests of the oedometer analysis, sample assembly and scene (small and fast).
set(oedometer_test_sources analysis_test.cc assembly_test.cc)
# The scene tests need the DEM engine (see dem/oedometer/CMakeLists.txt).
if(EXISTS ${CMAKE_SOURCE_DIR}/dem/engine.h AND EXISTS ${CMAKE_SOURCE_DIR}/core/results_schema.h)
  list(APPEND oedometer_test_sources rigid_settle_test.cc scene_test.cc)
endif()
ct2dem_add_test(NAME oedometer_tests
  SOURCES ${oedometer_test_sources}
  LIBS ct2dem_oedometer
  LABELS unit)
# The source tree for the bundled-sample test (CTest's environment may not carry
# CT2DEM_SOURCE_DIR; see the report of the oedometer issue).
target_compile_definitions(oedometer_tests PRIVATE CT2DEM_OEDOMETER_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
