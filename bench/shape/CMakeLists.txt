# shape_bench: error against SH degree, transform against least squares, throughput
# (results in bench/shape/RESULTS.md). Uses the tests' grain rasteriser.
if(TARGET ct2dem_plot)
  add_executable(shape_bench shape_bench.cc ${CMAKE_SOURCE_DIR}/tests/shape/shape_test_util.cc)
  target_link_libraries(shape_bench PRIVATE ct2dem_shape ct2dem_plot ct2dem_warnings)
endif()
add_executable(shape_descriptor_report descriptor_report.cc)
target_link_libraries(shape_descriptor_report PRIVATE ct2dem_core ct2dem_warnings)
