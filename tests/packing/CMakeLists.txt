ct2dem_add_test(NAME packing_tests
  SOURCES packing_test.cc mesh_io_test.cc cli_test.cc
  LIBS ct2dem_packing
  LABELS unit)
ct2dem_add_test(NAME packing_integration_tests
  SOURCES executable_test.cc
  LIBS ct2dem_packing
  LABELS integration)
add_dependencies(packing_integration_tests ct2dem-packing)
