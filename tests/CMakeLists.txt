# Test support: temporary directories, the phantom fixture, helpers to run executables.
add_library(ct2dem_test_support STATIC support/test_support.cc)
target_link_libraries(ct2dem_test_support PUBLIC ct2dem_core GTest::gtest)
target_compile_definitions(ct2dem_test_support PRIVATE
  CT2DEM_TEST_BIN_DIR="${CMAKE_BINARY_DIR}/bin" CT2DEM_TEST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

add_subdirectory(core)
foreach(stage IN ITEMS imaging shape packing dem pipeline)
  if(stage IN_LIST CT2DEM_STAGES AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/integration/CMakeLists.txt)
  add_subdirectory(integration)
endif()
