# ct2dem_phantom: the synthetic µCT phantom with exact ground truth, and ct2dem-phantom.
add_library(ct2dem_phantom
  phantom.cc
  cli.cc
  internal/grain.cc
  internal/packing.cc
  internal/render.cc
)
add_library(ct2dem::phantom ALIAS ct2dem_phantom)
target_link_libraries(ct2dem_phantom
  PUBLIC ct2dem_core
  PRIVATE opencv_core opencv_imgproc opencv_imgcodecs ct2dem_warnings)

add_executable(ct2dem-phantom main.cc)
target_link_libraries(ct2dem-phantom PRIVATE ct2dem_phantom ct2dem_warnings)
