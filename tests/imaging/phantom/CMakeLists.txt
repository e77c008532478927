ct2dem_add_test(NAME phantom_tests
  SOURCES grain_test.cc phantom_test.cc
  LIBS ct2dem_phantom opencv_core
  LABELS unit)
ct2dem_add_test(NAME phantom_cli_tests
  SOURCES cli_test.cc
  LIBS ct2dem_phantom opencv_core opencv_imgcodecs
  LABELS integration)
