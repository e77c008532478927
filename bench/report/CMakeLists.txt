# bench_report: bench/REPORT.md from the stage benchmarks' CSVs (bench/TRADEOFF.md); run by
# bench/report.sh. Needs the plot library (OpenCV).
if(TARGET ct2dem_plot)
  add_library(ct2dem_bench_report STATIC report.cc)
  target_link_libraries(ct2dem_bench_report PUBLIC ct2dem_core PRIVATE ct2dem_plot ct2dem_warnings)
  add_executable(bench_report report_main.cc)
  target_link_libraries(bench_report PRIVATE ct2dem_bench_report ct2dem_warnings)
  if(CT2DEM_BUILD_TESTS)
    ct2dem_add_test(NAME bench_report_tests SOURCES report_test.cc LIBS ct2dem_bench_report
                    LABELS unit)
  endif()
endif()
