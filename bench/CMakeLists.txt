# Benchmarks: run time against error, and peers side by side. Built with the project, never run
# by ctest's default; see each bench/<stage>/README.md and bench/RESULTS.md.
foreach(stage IN ITEMS imaging shape packing dem pipeline)
  if(stage IN_LIST CT2DEM_STAGES AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
# bench_report: bench/REPORT.md from every stage's CSVs (bench/report.sh).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/report/CMakeLists.txt)
  add_subdirectory(report)
endif()
