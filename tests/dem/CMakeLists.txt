# Oedometer tests have their own folder; keep these lines when editing this file.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/oedometer/CMakeLists.txt)
  add_subdirectory(oedometer)
endif()
# DEM engine tests follow.
ct2dem_add_test(NAME dem_tests
  SOURCES engine_test.cc scene_test.cc crush_test.cc stress_test.cc
  LIBS ct2dem_dem
  LABELS unit)
target_compile_definitions(dem_tests PRIVATE CT2DEM_TEST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
