# Project-wide compile settings and helpers for libraries, executables and tests.
add_library(ct2dem_warnings INTERFACE)
target_compile_options(ct2dem_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wnon-virtual-dtor -Wno-unused-parameter)
if(CT2DEM_WERROR)
  target_compile_options(ct2dem_warnings INTERFACE -Werror)
endif()
if(CT2DEM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# ct2dem_add_test(NAME name SOURCES a.cc b.cc LIBS lib... [LABELS unit|integration])
# One GoogleTest executable; each TEST becomes a CTest test carrying the labels.
function(ct2dem_add_test)
  cmake_parse_arguments(T "" "NAME" "SOURCES;LIBS;LABELS" ${ARGN})
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} ct2dem_test_support GTest::gtest GTest::gtest_main
                        ct2dem_warnings)
  set_target_properties(${T_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  # One ENVIRONMENT entry only: gtest_discover_tests splits a list of them into separate
  # properties. The source dir reaches the tests as a compile definition of the support library.
  gtest_discover_tests(${T_NAME}
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR}
    PROPERTIES LABELS "${T_LABELS}"
               ENVIRONMENT "CT2DEM_BIN_DIR=${CMAKE_BINARY_DIR}/bin"
    DISCOVERY_TIMEOUT 60)
endfunction()
