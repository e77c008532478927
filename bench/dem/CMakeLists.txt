# DEM engine throughput on the peer scenes (see RESULTS.md); built, not run by ctest.
add_executable(bench_dem bench_dem.cc)
target_link_libraries(bench_dem PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(bench_dem PRIVATE ${CMAKE_SOURCE_DIR})
if(TARGET ct2dem_plot)
  target_link_libraries(bench_dem PRIVATE ct2dem_plot)
  target_compile_definitions(bench_dem PRIVATE CT2DEM_BENCH_HAVE_PLOT=1)
endif()
