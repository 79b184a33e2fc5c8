# liftkit_core: what every library shares: the error types (error.h), atomic file writes,
# benchmark statistics, markup escaping, path roles and their checks (paths.h), helper
# processes, zip archive checks (zip_check.h, zlib). Torch-free and HDF5-free.
add_library(liftkit_core atomic_file.cpp bench_stats.cpp markup.cpp paths.cpp process.cpp utf8.cpp zip_check.cpp)
target_link_libraries(liftkit_core PUBLIC liftkit_include PRIVATE liftkit_warnings ZLIB::ZLIB)
