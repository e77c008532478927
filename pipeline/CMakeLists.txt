# ct2dem_pipeline: the make-style driver (`ct2dem`), which runs the stage executables from one
# TOML file. It never links a stage: it only runs their executables and reads their files.
add_library(ct2dem_pipeline
  cli.cc
  config.cc
  driver.cc
  fingerprint.cc
  graph.cc
  internal/spawn.cc
  merge.cc
  report.cc
  state.cc
)
add_library(ct2dem::pipeline ALIAS ct2dem_pipeline)
target_link_libraries(ct2dem_pipeline PUBLIC ct2dem_core
                      PRIVATE tomlplusplus::tomlplusplus ct2dem_warnings)

add_executable(ct2dem main.cc)
target_link_libraries(ct2dem PRIVATE ct2dem_pipeline ct2dem_warnings)
# The report draws descriptor plots when the lead's plot library is built.
if(TARGET ct2dem_plot)
  target_link_libraries(ct2dem_pipeline PRIVATE ct2dem_plot)
  target_compile_definitions(ct2dem_pipeline PRIVATE CT2DEM_HAVE_PLOT)
endif()
