add_library(ct2dem_shape_test_util STATIC shape_test_util.cc)
target_link_libraries(ct2dem_shape_test_util PUBLIC ct2dem_core)

ct2dem_add_test(NAME shape_tests
  SOURCES sh_transform_test.cc descriptors_test.cc grain_fit_test.cc stress_test.cc
          chunk_reader_test.cc shapes_writer_test.cc
  LIBS ct2dem_shape ct2dem_shape_test_util
  LABELS unit)

ct2dem_add_test(NAME shape_cli_tests
  SOURCES cli_test.cc
  LIBS ct2dem_shape ct2dem_shape_test_util
  LABELS integration)

# Accuracy on the phantom's grains (needs imaging/phantom, i.e. CT2DEM_STAGES with imaging).
if(TARGET ct2dem_phantom)
  ct2dem_add_test(NAME shape_phantom_tests
    SOURCES phantom_fit_test.cc
    LIBS ct2dem_shape ct2dem_phantom
    LABELS unit)
endif()
