# libFuzzer targets for the readers (issue: hardening). Configure a separate build with clang:
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -DCT2DEM_FUZZ=ON -DCT2DEM_BUILD_TESTS=OFF
#   cmake --build build-fuzz --target fuzz_json fuzz_h5_schemas
#   build-fuzz/bin/fuzz_json -max_total_time=600 fuzz/corpus/json
# Every target also builds as a plain regression runner over its corpus (fuzz_<x>_regress),
# which ctest runs in the normal build, so crashes found once stay fixed.
function(ct2dem_add_fuzzer name source)
  cmake_parse_arguments(F "" "" "LIBS" ${ARGN})
  if(CT2DEM_FUZZ)
    add_executable(${name} ${source})
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${name} PRIVATE ${F_LIBS})
  endif()
  if(CT2DEM_BUILD_TESTS)
    add_executable(${name}_regress ${source} regress_main.cc)
    target_link_libraries(${name}_regress PRIVATE ${F_LIBS})
    set_target_properties(${name}_regress PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
    string(REPLACE "fuzz_" "" corpus ${name})
    add_test(NAME ${name}_regress COMMAND ${name}_regress ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${corpus})
    # libhdf5 itself over-allocates and leaks on some corrupt files (found by fuzz_h5_schemas;
    # not our code): under ASan let malloc fail softly and skip leak checks for these runners.
    set_tests_properties(${name}_regress PROPERTIES LABELS unit
                         ENVIRONMENT "ASAN_OPTIONS=allocator_may_return_null=1:detect_leaks=0")
  endif()
endfunction()

ct2dem_add_fuzzer(fuzz_json fuzz_json.cc LIBS ct2dem_core)
ct2dem_add_fuzzer(fuzz_h5_schemas fuzz_h5_schemas.cc LIBS ct2dem_core)
