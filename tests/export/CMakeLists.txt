# The export suite: ONNX graphs against LibTorch through ONNX Runtime (node + npm's
# onnxruntime-node) and Triton configs.
add_executable(liftkit_export_tests
  test_main.cpp
  onnx_export_test.cpp
  triton_config_test.cpp
)
target_link_libraries(liftkit_export_tests PRIVATE liftkit_export GTest::gtest liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_export_tests)
add_test(NAME export COMMAND liftkit_export_tests)
add_test(NAME export_cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_export_cli.py
                                 $<TARGET_FILE:liftkit>)
