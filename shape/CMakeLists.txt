# ct2dem_shape: SH fit per grain (FFTW in φ, Gauss–Legendre in θ), closed meshes (CGAL checks),
# descriptors; ct2dem-shape is its command.
add_library(ct2dem_shape
  chunk_reader.cc
  cli.cc
  descriptors.cc
  grain_fit.cc
  mesh.cc
  mesh_io.cc
  sh_transform.cc
  shapes_writer.cc
)
add_library(ct2dem::shape ALIAS ct2dem_shape)
# ZLIB::ZLIB (chunk_reader.cc inflates labels.h5 chunks) is imported by VTK's find_package in
# cmake/Dependencies.cmake, which every configuration runs.
target_link_libraries(ct2dem_shape
  PUBLIC ct2dem_core
  PRIVATE PkgConfig::FFTW3 CGAL::CGAL ZLIB::ZLIB ct2dem_vtkio ct2dem_warnings)

add_executable(ct2dem-shape main.cc)
target_link_libraries(ct2dem-shape PRIVATE ct2dem_shape ct2dem_warnings)
