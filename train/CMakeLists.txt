# liftkit_train: typed run configs (TOML), the trainer, crash-safe checkpoints.
add_library(liftkit_train
  toml.cpp
  toml_values.cpp
  config.cpp
  model_table.cpp
  schedule.cpp
  adam_step.cpp
  adam_kernel.cpp
  step.cpp
  distributed.cpp
  launcher.cpp
  checkpoint.cpp
  run_files.cpp
  plot_svg.cpp
  progress.cpp
  trainer.cpp
  bench_train.cpp
)
target_link_libraries(liftkit_train PUBLIC liftkit_models liftkit_data liftkit_core liftkit_include
                      PRIVATE liftkit_warnings fmt::fmt tomlplusplus::tomlplusplus)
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
