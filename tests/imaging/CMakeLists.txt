if(TARGET ct2dem_phantom AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/phantom/CMakeLists.txt)
  add_subdirectory(phantom)
endif()
# Imaging tests follow (owned by the imaging work).
ct2dem_add_test(NAME imaging_tests
  SOURCES passes_test.cc cli_test.cc
  LIBS ct2dem_imaging opencv_core opencv_imgcodecs
  LABELS unit)
if(TARGET ct2dem_phantom)
  ct2dem_add_test(NAME imaging_phantom_tests
    SOURCES phantom_accuracy_test.cc slab_test.cc stress_test.cc rings_test.cc
    LIBS ct2dem_imaging ct2dem_phantom
    LABELS unit)
endif()
