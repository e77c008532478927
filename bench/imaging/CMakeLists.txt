# Imaging benchmarks (built, never run by ctest); see README.md and RESULTS.md here.
add_executable(imaging_labels_report labels_report.cc)
target_link_libraries(imaging_labels_report PRIVATE ct2dem_core opencv_core opencv_imgcodecs
                      ct2dem_warnings)
add_executable(imaging_scaling scaling.cc)
target_link_libraries(imaging_scaling PRIVATE ct2dem_imaging ct2dem_warnings)
if(TARGET ct2dem_phantom)
  add_executable(imaging_accuracy_table accuracy_table.cc)
  target_link_libraries(imaging_accuracy_table PRIVATE ct2dem_imaging ct2dem_phantom
                        ct2dem_warnings)
endif()
add_executable(imaging_compare_labels compare_labels.cc)
target_link_libraries(imaging_compare_labels PRIVATE ct2dem_imaging ct2dem_warnings)
