# The oedometer (1-D compression) analysis and scene have their own folder and library,
# ct2dem_oedometer, built on the engine; keep these lines when editing this file.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/oedometer/CMakeLists.txt)
  add_subdirectory(oedometer)
endif()
# The DEM engine (ct2dem_dem) and ct2dem-dem follow.
add_library(ct2dem_dem
  cli.cc
  contact.cc
  crush.cc
  engine.cc
  pair_avx512.cc
  scene.cc
  wall_avx512.cc
)
add_library(ct2dem::dem ALIAS ct2dem_dem)
# sqrt of a negative number never happens in the force passes (arguments are squares or
# overlaps > 0); without errno the compiler emits sqrtsd inline with no libm fallback branch.
# Results are unchanged (IEEE sqrt either way).
# No contraction of a*b + c into FMA: the AVX2 pair pass (engine.cc, chosen at run time) and
# the scalar one must round identically, and results must not depend on the machine.
target_compile_options(ct2dem_dem PRIVATE -fno-math-errno -ffp-contract=off)
target_link_libraries(ct2dem_dem PUBLIC ct2dem_core PRIVATE ct2dem_vtkio tomlplusplus::tomlplusplus
                      ct2dem_warnings)
if(TARGET ct2dem_plot)
  target_link_libraries(ct2dem_dem PRIVATE ct2dem_plot)
  target_compile_definitions(ct2dem_dem PRIVATE CT2DEM_DEM_HAVE_PLOT=1)
endif()

add_executable(ct2dem-dem main.cc dispatch.cc)
target_link_libraries(ct2dem-dem PRIVATE ct2dem_dem ct2dem_warnings)
# `ct2dem-dem oedometer` runs ct2dem_oedometer's command when its scene is built.
if(TARGET ct2dem_oedometer AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/oedometer/cli.h)
  target_link_libraries(ct2dem-dem PRIVATE ct2dem_oedometer)
  target_compile_definitions(ct2dem-dem PRIVATE CT2DEM_DEM_WITH_OEDOMETER=1)
endif()
