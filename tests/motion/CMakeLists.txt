# The motion suite: the BVH reader/writer and solver (GoogleTest), `liftkit bvh` / `infer` /
# `view` end to end, and the viewer page in headless chromium.
add_executable(liftkit_motion_tests
  bvh_test.cpp
  bvh_solve_test.cpp
  ground_test.cpp
)
target_link_libraries(liftkit_motion_tests PRIVATE liftkit_motion GTest::gtest GTest::gtest_main liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_motion_tests)
add_test(NAME motion COMMAND liftkit_motion_tests)
add_test(NAME motion_cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_motion_cli.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME viewer COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_viewer.py $<TARGET_FILE:liftkit>)
