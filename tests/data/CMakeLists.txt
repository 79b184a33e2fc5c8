# Torch-free suite: format, geometry, synthetic data, samplers.
add_executable(liftkit_data_tests
  test_main.cpp
  format_test.cpp
  format_validation_test.cpp
  format_io_test.cpp
  camera_test.cpp
  synth_test.cpp
  sampler_test.cpp
  keypoints_2d_test.cpp
)
target_link_libraries(liftkit_data_tests PRIVATE liftkit_data GTest::gtest liftkit_warnings
                      HDF5::HDF5 fmt::fmt)
target_compile_definitions(liftkit_data_tests PRIVATE LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                           LIFTKIT_PYTHON="${Python3_EXECUTABLE}")
add_test(NAME data COMMAND liftkit_data_tests)

# The npz importer, on small npz files the test builds itself.
add_test(NAME import_videopose3d
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_import_videopose3d.py
                 ${PROJECT_SOURCE_DIR}/data/import_videopose3d.py $<TARGET_FILE:liftkit>)
