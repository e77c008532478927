# ct2dem_oedometer: one-dimensional compression of crushable agglomerates: analysis (void ratio,
# gradings, breakage, yield, Weibull), sample assembly, and the scene on the DEM engine.
add_library(ct2dem_oedometer
  analysis.cc
  assembly.cc
)
add_library(ct2dem::oedometer ALIAS ct2dem_oedometer)
target_link_libraries(ct2dem_oedometer PUBLIC ct2dem_core PRIVATE ct2dem_plot ct2dem_warnings)
