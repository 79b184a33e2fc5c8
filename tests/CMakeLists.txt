# Few test binaries, each run once by ctest (a libtorch binary needs ~0.6 s to start).
find_package(GTest REQUIRED)

# Torch-free suite: format, geometry, synthetic data, samplers.
add_executable(liftkit_data_tests
  data/test_main.cpp
  data/format_test.cpp
  data/camera_test.cpp
  data/synth_test.cpp
  data/sampler_test.cpp
)
target_link_libraries(liftkit_data_tests PRIVATE liftkit_data GTest::gtest liftkit_warnings
                      HDF5::HDF5 fmt::fmt)
target_compile_definitions(liftkit_data_tests PRIVATE
  LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME data COMMAND liftkit_data_tests)

# End-to-end through the real binary: exit codes and messages.
# cli and importer tests: enabled by their files
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_cli.py)
  add_test(NAME cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_cli.py
           $<TARGET_FILE:liftkit>)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/data/test_import_videopose3d.py)
  add_test(NAME import_videopose3d COMMAND /usr/bin/python3
           ${CMAKE_CURRENT_SOURCE_DIR}/data/test_import_videopose3d.py
           ${PROJECT_SOURCE_DIR}/data/import_videopose3d.py $<TARGET_FILE:liftkit>)
endif()
