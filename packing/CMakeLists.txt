# ct2dem_packing: fills closed grain surfaces with bonded balls (crushable agglomerates).
# CGAL is used by mesh_query.cc only (inside and distance queries, mesh checks).
add_library(ct2dem_packing
  cli.cc
  envelope.cc
  mesh_query.cc
  packing.cc
)
add_library(ct2dem::packing ALIAS ct2dem_packing)
target_link_libraries(ct2dem_packing PUBLIC ct2dem_core PRIVATE CGAL::CGAL ct2dem_vtkio
                      ct2dem_warnings)

add_executable(ct2dem-packing main.cc)
target_link_libraries(ct2dem-packing PRIVATE ct2dem_packing ct2dem_warnings)
