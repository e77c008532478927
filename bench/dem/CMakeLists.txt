# DEM engine throughput on the peer scenes (see RESULTS.md); built, not run by ctest.
# The peers are timed as whole processes, so bench_dem links the engine only: --as-needed drops
# the shared libraries that ct2dem_dem's other objects (crush, cli, scene: HDF5, VTK, OpenCV
# through ct2dem_plot) would otherwise load into every run, ~150 of them, ≈ 0.25 CPU s.
add_executable(bench_dem bench_dem.cc)
target_link_libraries(bench_dem PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(bench_dem PRIVATE ${CMAKE_SOURCE_DIR})
target_link_options(bench_dem PRIVATE "LINKER:--as-needed")
# `bench_dem tradeoff` runs bench_dem_tradeoff (the run-time-against-error curve of the crushing
# scene, with its PNG): build both together.
add_executable(bench_dem_tradeoff tradeoff_bench.cc)
target_link_libraries(bench_dem_tradeoff PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(bench_dem_tradeoff PRIVATE ${CMAKE_SOURCE_DIR})
if(TARGET ct2dem_plot)
  target_link_libraries(bench_dem_tradeoff PRIVATE ct2dem_plot)
  target_compile_definitions(bench_dem_tradeoff PRIVATE CT2DEM_BENCH_HAVE_PLOT=1)
endif()
add_dependencies(bench_dem bench_dem_tradeoff)
# Issue 9's numerical stress cases at bench size (STRESS.md); built, not run by ctest.
add_executable(dem_stress_bench stress_bench.cc)
target_link_libraries(dem_stress_bench PRIVATE ct2dem_dem ct2dem_warnings)
target_include_directories(dem_stress_bench PRIVATE ${CMAKE_SOURCE_DIR})
