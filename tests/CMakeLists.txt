# Tests mirror the source tree: one GoogleTest binary per library, each run once by
# ctest (a libtorch binary needs ~0.6 s just to start), plus end-to-end CLI tests.
find_package(GTest REQUIRED)

add_subdirectory(core)
add_subdirectory(data)
add_subdirectory(models)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(experiments)
add_subdirectory(export)
add_subdirectory(motion)
add_subdirectory(cli)
add_subdirectory(corpus)
