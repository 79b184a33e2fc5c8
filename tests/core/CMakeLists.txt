# The core suite: the shared utilities every library uses (torch-free, starts instantly).
add_executable(liftkit_core_tests bench_stats_test.cpp markup_test.cpp paths_test.cpp zip_check_test.cpp)
target_compile_definitions(liftkit_core_tests PRIVATE LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(liftkit_core_tests PRIVATE liftkit_core GTest::gtest_main liftkit_warnings)
add_test(NAME core COMMAND liftkit_core_tests)
