# Experiments suite: plan files (override layering, file:line errors, the shipped plans) and
# the result tables. The runner itself is tested end to end in tests/cli/test_experiment.py.
add_executable(liftkit_experiments_tests test_main.cpp plan_test.cpp results_test.cpp seeds_test.cpp)
target_link_libraries(liftkit_experiments_tests PRIVATE liftkit_experiments GTest::gtest
                      liftkit_warnings fmt::fmt nlohmann_json::nlohmann_json)
liftkit_use_torch(liftkit_experiments_tests)
# The shipped plans are tested too; found through the source tree.
target_compile_definitions(liftkit_experiments_tests PRIVATE LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME experiments COMMAND liftkit_experiments_tests)
