# The phantom (synthetic µCT with exact truth) has its own folder and library, ct2dem_phantom.
option(CT2DEM_WITH_PHANTOM "Build the phantom generator" ON)
if(CT2DEM_WITH_PHANTOM AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/phantom/CMakeLists.txt)
  add_subdirectory(phantom)
endif()
# ct2dem_imaging and ct2dem-imaging follow (owned by the imaging work).
add_library(ct2dem_imaging passes.cc nlmeans.cc reader.cc rings.cc segment.cc slab.cc output.cc evaluate.cc
            watershed_ascent.cc cli.cc)
add_library(ct2dem::imaging ALIAS ct2dem_imaging)
target_link_libraries(ct2dem_imaging PUBLIC ct2dem_core
                      PRIVATE opencv_core opencv_imgproc opencv_imgcodecs opencv_photo ct2dem_warnings)
add_executable(ct2dem-imaging main.cc)
target_link_libraries(ct2dem-imaging PRIVATE ct2dem_imaging ct2dem_warnings)
