# Tests mirror the source tree: one GoogleTest binary per library, each run once by
# ctest (a libtorch binary needs ~0.6 s just to start), plus end-to-end CLI tests.
find_package(GTest REQUIRED)

foreach(dir data models train eval export experiments cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
