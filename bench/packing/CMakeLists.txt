# Resolution study and throughput of the packing stage (built, not run by ctest).
add_executable(packing_bench packing_bench.cc)
target_link_libraries(packing_bench PRIVATE ct2dem_packing ct2dem_warnings)
if(TARGET ct2dem_plot)
  target_link_libraries(packing_bench PRIVATE ct2dem_plot)
  target_compile_definitions(packing_bench PRIVATE CT2DEM_HAVE_PLOT=1)
endif()
