# ct2dem_oedometer: one-dimensional compression of crushable agglomerates: analysis (void ratio,
# gradings, breakage, yield, Weibull), sample assembly, and the scene on the DEM engine.
add_library(ct2dem_oedometer
  analysis.cc
  assembly.cc
)
add_library(ct2dem::oedometer ALIAS ct2dem_oedometer)
target_link_libraries(ct2dem_oedometer PUBLIC ct2dem_core PRIVATE ct2dem_plot ct2dem_warnings)
# The scene needs the DEM engine (ct2dem_dem, defined after this folder in dem/CMakeLists.txt).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/../engine.h AND EXISTS ${CMAKE_SOURCE_DIR}/core/results_schema.h)
  target_sources(ct2dem_oedometer PRIVATE cli.cc rigid_settle.cc scene.cc scene_file.cc)
  target_link_libraries(ct2dem_oedometer PUBLIC ct2dem_dem PRIVATE tomlplusplus::tomlplusplus ct2dem_vtkio)
  target_compile_definitions(ct2dem_oedometer PUBLIC CT2DEM_OEDOMETER_HAVE_SCENE=1)
endif()
