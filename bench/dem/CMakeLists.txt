# DEM engine throughput on the peer scenes (see RESULTS.md); built, not run by ctest.
add_executable(bench_dem bench_dem.cc)
target_link_libraries(bench_dem PRIVATE ct2dem_dem ct2dem_warnings)
