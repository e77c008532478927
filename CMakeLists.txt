cmake_minimum_required(VERSION 3.25)
# C is enabled because FindHDF5 compiles C probes.
project(ct2dem VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(CT2DEM_WERROR "Treat compiler warnings as errors" OFF)
option(CT2DEM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CT2DEM_BUILD_TESTS "Build the GoogleTest suites" ON)
option(CT2DEM_BUILD_BENCH "Build the benchmarks under bench/" ON)
# Stages to build. A developer working on one stage can build only it (and core), so that
# another stage's unfinished work never breaks their build: -DCT2DEM_STAGES=shape
set(CT2DEM_STAGES "imaging;shape;packing;dem;pipeline" CACHE STRING "Stages to build")

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(Dependencies)
include(Ct2demHelpers)
include(GitSha)

if(CT2DEM_BUILD_TESTS)
  enable_testing()
endif()

option(CT2DEM_FUZZ "Build libFuzzer targets (needs clang)" OFF)
if(CT2DEM_FUZZ)
  # Coverage instrumentation for every library the fuzzers reach.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

add_subdirectory(core)
foreach(stage IN ITEMS imaging shape packing dem pipeline)
  if(stage IN_LIST CT2DEM_STAGES AND EXISTS ${CMAKE_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
if(CT2DEM_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(CT2DEM_BUILD_TESTS OR CT2DEM_FUZZ)
  add_subdirectory(fuzz)
endif()
if(CT2DEM_BUILD_BENCH AND EXISTS ${CMAKE_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()

# Formatting: `cmake --build build --target format-check` fails on any file clang-format would
# change; `--target format` rewrites them.
find_program(CLANG_FORMAT_EXE NAMES clang-format clang-format-14)
if(CLANG_FORMAT_EXE)
  add_custom_target(format-check
    COMMAND ${CMAKE_COMMAND} -DCLANG_FORMAT=${CLANG_FORMAT_EXE} -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
            -DMODE=check -P ${CMAKE_SOURCE_DIR}/cmake/FormatSources.cmake
    COMMENT "Checking formatting with clang-format")
  add_custom_target(format
    COMMAND ${CMAKE_COMMAND} -DCLANG_FORMAT=${CLANG_FORMAT_EXE} -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
            -DMODE=fix -P ${CMAKE_SOURCE_DIR}/cmake/FormatSources.cmake
    COMMENT "Formatting sources with clang-format")
endif()
