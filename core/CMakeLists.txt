# ct2dem_core: errors, RunMain/CLI conventions, logging, progress, JSON, hashing, the HDF5
# wrapper (the only user of hdf5.h), provenance and one schema header per file kind.
add_library(ct2dem_core
  agglomerates_schema.cc
  atomic_file.cc
  cli.cc
  h5.cc
  hash.cc
  json.cc
  labels_schema.cc
  log.cc
  mesh_io.cc
  progress.cc
  provenance.cc
  results_schema.cc
  sh_basis.cc
  shapes_schema.cc
  truth_schema.cc
  version.cc
)
add_library(ct2dem::core ALIAS ct2dem_core)
add_dependencies(ct2dem_core ct2dem_git_sha)
target_include_directories(ct2dem_core PUBLIC ${CMAKE_SOURCE_DIR} PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_compile_definitions(ct2dem_core PRIVATE CT2DEM_VERSION="${PROJECT_VERSION}")
target_link_libraries(ct2dem_core
  PUBLIC fmt::fmt CLI11::CLI11 OpenMP::OpenMP_CXX Eigen3::Eigen
  PRIVATE ct2dem::hdf5 PkgConfig::XXHASH ct2dem_warnings)

# ct2dem_vtkio: ParaView writers (.vtp, .vtu, .pvd), shared by shape, packing and dem.
add_library(ct2dem_vtkio vtk_io.cc)
add_library(ct2dem::vtkio ALIAS ct2dem_vtkio)
target_link_libraries(ct2dem_vtkio PUBLIC ct2dem_core PRIVATE VTK::CommonCore VTK::CommonDataModel
                      VTK::IOXML ct2dem_warnings)

# ct2dem_plot: PNG plots drawn with OpenCV (reports, benchmarks, crushing and compression curves).
add_library(ct2dem_plot plot.cc)
add_library(ct2dem::plot ALIAS ct2dem_plot)
target_link_libraries(ct2dem_plot PUBLIC ct2dem_core PRIVATE opencv_core opencv_imgproc
                      opencv_imgcodecs ct2dem_warnings)
