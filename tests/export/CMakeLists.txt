# The export suite: ONNX graphs against LibTorch through ONNX Runtime (node + npm's
# onnxruntime-node), Triton configs, VideoPose3D checkpoint import.
add_executable(liftkit_export_tests
  test_main.cpp
  onnx_export_test.cpp
  triton_config_test.cpp
  bvh_test.cpp
  bvh_solve_test.cpp
)
target_link_libraries(liftkit_export_tests PRIVATE liftkit_export GTest::gtest liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_export_tests)
add_test(NAME export COMMAND liftkit_export_tests)
add_test(NAME export_cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_export_cli.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME videopose3d_import
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_videopose3d_checkpoint.py
                 ${PROJECT_SOURCE_DIR}/export/videopose3d_checkpoint.py $<TARGET_FILE:liftkit>)
add_test(NAME motion_cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_motion_cli.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME viewer COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_viewer.py $<TARGET_FILE:liftkit>)
