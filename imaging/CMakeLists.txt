# The phantom (synthetic µCT with exact truth) has its own folder and library, ct2dem_phantom.
option(CT2DEM_WITH_PHANTOM "Build the phantom generator" ON)
if(CT2DEM_WITH_PHANTOM AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/phantom/CMakeLists.txt)
  add_subdirectory(phantom)
endif()
# ct2dem_imaging and ct2dem-imaging follow (owned by the imaging work).
