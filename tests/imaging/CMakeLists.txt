if(TARGET ct2dem_phantom AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/phantom/CMakeLists.txt)
  add_subdirectory(phantom)
endif()
# Imaging tests follow (owned by the imaging work).
