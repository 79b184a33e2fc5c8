# Trainer suite: TOML parser, configs, schedules, plots, checkpoints, resume, overfit.
file(GLOB LIFTKIT_TRAIN_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(liftkit_train_tests ${LIFTKIT_TRAIN_TEST_SOURCES})
target_link_libraries(liftkit_train_tests PRIVATE liftkit_train GTest::gtest liftkit_warnings fmt::fmt ZLIB::ZLIB)
liftkit_use_torch(liftkit_train_tests)
# The shipped configs are tested too; found through the source tree.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/config_test.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/run_files_test.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME train COMMAND liftkit_train_tests --gtest_filter=-EveryFamily/FamilyLearning.*:SemiSupervisedLearning.*)
# Every family trains to a stated accuracy (about a minute): its own entry, so ctest -j runs
# it beside the rest of the suite.
add_test(NAME train_learning COMMAND liftkit_train_tests --gtest_filter=EveryFamily/FamilyLearning.*)
# The trajectory model and semi-supervision learn what they must (about a minute).
add_test(NAME semi_supervised_learning COMMAND liftkit_train_tests --gtest_filter=SemiSupervisedLearning.*)
add_test(NAME videopose3d_import
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_videopose3d_checkpoint.py
                 ${PROJECT_SOURCE_DIR}/train/videopose3d_checkpoint.py $<TARGET_FILE:liftkit>)
