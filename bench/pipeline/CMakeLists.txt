# Driver overhead: what deciding "nothing to do" costs (hashing cold vs. the size+mtime cache).
add_executable(pipeline_hash_bench hash_cache_bench.cc)
target_link_libraries(pipeline_hash_bench PRIVATE ct2dem_pipeline ct2dem_warnings)
