# Every find_package of the project lives here, so that the dependency set is visible in one
# place. Stages link the heavy libraries PRIVATE (see DESIGN.md).
find_package(PkgConfig REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
# OpenCVConfig.cmake ships only in libopencv-dev, which pulls every OpenCV module (contrib,
# dnn, viz, ...). We need four (photo: non-local means in imaging), so the set-up installs only
# their -dev packages and this falls back to finding headers and libraries directly, as imported
# targets of the same names.
find_package(OpenCV 4 QUIET COMPONENTS core imgproc imgcodecs photo)
if(NOT OpenCV_FOUND)
  find_path(CT2DEM_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
  foreach(component IN ITEMS core imgproc imgcodecs photo)
    find_library(CT2DEM_OPENCV_${component}_LIBRARY opencv_${component} REQUIRED)
    if(NOT TARGET opencv_${component})
      add_library(opencv_${component} UNKNOWN IMPORTED)
      set_target_properties(opencv_${component} PROPERTIES
        IMPORTED_LOCATION ${CT2DEM_OPENCV_${component}_LIBRARY}
        INTERFACE_INCLUDE_DIRECTORIES ${CT2DEM_OPENCV_INCLUDE_DIR})
    endif()
  endforeach()
  message(STATUS "OpenCV (core, imgproc, imgcodecs, photo) found in ${CT2DEM_OPENCV_INCLUDE_DIR}")
endif()
# CGAL 5.5 is header-only; it pulls in GMP/MPFR for exact kernels.
find_package(CGAL 5.5 REQUIRED)
find_package(VTK 9.1 REQUIRED COMPONENTS CommonCore CommonDataModel IOXML)
if(CT2DEM_BUILD_TESTS)
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# HDF5's FindModule gives variables, not a target; wrap them once.
if(NOT TARGET ct2dem::hdf5)
  add_library(ct2dem_hdf5 INTERFACE)
  target_include_directories(ct2dem_hdf5 SYSTEM INTERFACE ${HDF5_C_INCLUDE_DIRS})
  target_link_libraries(ct2dem_hdf5 INTERFACE ${HDF5_C_LIBRARIES})
  target_compile_definitions(ct2dem_hdf5 INTERFACE ${HDF5_C_DEFINITIONS})
  add_library(ct2dem::hdf5 ALIAS ct2dem_hdf5)
endif()
