# DEM engine throughput on the peer scenes (see RESULTS.md); built, not run by ctest.
add_executable(bench_dem bench_dem.cc)
target_link_libraries(bench_dem PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(bench_dem PRIVATE ${CMAKE_SOURCE_DIR})
if(TARGET ct2dem_plot)
  target_link_libraries(bench_dem PRIVATE ct2dem_plot)
  target_compile_definitions(bench_dem PRIVATE CT2DEM_BENCH_HAVE_PLOT=1)
endif()
# Issue 9's numerical stress cases at bench size (STRESS.md); built, not run by ctest.
add_executable(dem_stress_bench stress_bench.cc)
target_link_libraries(dem_stress_bench PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(dem_stress_bench PRIVATE ${CMAKE_SOURCE_DIR})
