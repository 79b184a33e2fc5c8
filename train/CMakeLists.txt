# liftkit_config: typed run configs (train/config.h) and the TOML layer under them
# (train/toml.h). Torch-free: experiments' plans, the fuzz targets and anything else that
# only reads or writes configs link this, not the trainer.
add_library(liftkit_config toml.cpp toml_values.cpp config.cpp)
target_link_libraries(liftkit_config PUBLIC liftkit_model_options liftkit_data liftkit_core liftkit_include
                      PRIVATE liftkit_warnings fmt::fmt tomlplusplus::tomlplusplus)

# liftkit_train: the trainer, crash-safe checkpoints, run directories, the VideoPose3D import.
add_library(liftkit_train
  model_table.cpp
  schedule.cpp
  adam_step.cpp
  adam_kernel.cpp
  step.cpp
  semi_supervised.cpp
  distributed.cpp
  launcher.cpp
  checkpoint.cpp
  run_files.cpp
  plot_svg.cpp
  progress.cpp
  run_dir.cpp
  resume.cpp
  stop_signals.cpp
  data_parallel.cpp
  trainer.cpp
  job.cpp
  bench_train.cpp
  videopose3d_import.cpp
)
target_link_libraries(liftkit_train PUBLIC liftkit_config liftkit_models liftkit_data liftkit_core liftkit_include
                      PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_train)
# `liftkit models` falls back to the source tree's configs/ when the binary has moved.
set_source_files_properties(model_table.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The fused Adam loop calls std::sqrt: without errno it vectorises (core/simd.h). No FMA
# contraction, so that the AVX-512 clone rounds as the AVX2 and SSE2 ones do (the same
# weights on any x86-64 machine).
# adam_kernel.cpp has no torch include, so it skips the precompiled header (whose flags
# these would not match).
set_source_files_properties(adam_kernel.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-ffp-contract=off"
                            SKIP_PRECOMPILE_HEADERS ON)

# `liftkit import videopose3d`: the VideoPose3D checkpoint reader travels inside the binary
# (python3 runs a temp copy) and reads the PyTorch pickle with this Python (python3-torch).
set(generated ${CMAKE_BINARY_DIR}/generated)
target_include_directories(liftkit_train PRIVATE ${generated})
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/videopose3d_checkpoint.py LIFTKIT_VP3D_SCRIPT)
file(CONFIGURE OUTPUT ${generated}/train/videopose3d_checkpoint_script.h
     CONTENT "// Generated from train/videopose3d_checkpoint.py by train/CMakeLists.txt.\n#pragma once\nnamespace liftkit::train {\ninline constexpr const char* kVideoPose3DCheckpointScript = R\"LIFTKITPY(@LIFTKIT_VP3D_SCRIPT@)LIFTKITPY\";\n}\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/videopose3d_checkpoint.py)
set_source_files_properties(videopose3d_import.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_PYTHON="${Python3_EXECUTABLE}")
