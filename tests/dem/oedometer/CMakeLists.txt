# Tests of the oedometer analysis, sample assembly and scene (small and fast).
ct2dem_add_test(NAME oedometer_tests
  SOURCES analysis_test.cc assembly_test.cc
  LIBS ct2dem_oedometer
  LABELS unit)
