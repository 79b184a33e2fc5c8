# The evaluation suite: metric known answers, grouping/weighting, reports, TTA, windowing,
# checkpoints and saved predictions, on tiny models and short sequences.
add_executable(liftkit_eval_tests
  test_main.cpp
  metrics_test.cpp
  report_test.cpp
  evaluate_test.cpp
)
target_link_libraries(liftkit_eval_tests PRIVATE liftkit_eval GTest::gtest liftkit_warnings
                      Eigen3::Eigen fmt::fmt)
liftkit_use_torch(liftkit_eval_tests)
add_test(NAME eval COMMAND liftkit_eval_tests)
target_compile_definitions(liftkit_eval_tests PRIVATE LIFTKIT_PYTHON="${Python3_EXECUTABLE}")
