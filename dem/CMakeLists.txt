# The oedometer (1-D compression) analysis and scene have their own folder and library,
# ct2dem_oedometer, built on the engine; keep these lines when editing this file.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/oedometer/CMakeLists.txt)
  add_subdirectory(oedometer)
endif()
# The DEM engine (ct2dem_dem) and ct2dem-dem follow.
