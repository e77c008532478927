# The git SHA is taken at build time (not configure time), so that a rebuilt binary never reports
# a stale SHA; the generated file is rewritten only when the SHA changes, so nothing relinks
# needlessly.
set(CT2DEM_GIT_SHA_FILE ${CMAKE_BINARY_DIR}/generated/ct2dem_git_sha.h)
add_custom_target(ct2dem_git_sha
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUTPUT=${CT2DEM_GIT_SHA_FILE}
          -P ${CMAKE_SOURCE_DIR}/cmake/WriteGitSha.cmake
  BYPRODUCTS ${CT2DEM_GIT_SHA_FILE}
  COMMENT "Reading git SHA")
