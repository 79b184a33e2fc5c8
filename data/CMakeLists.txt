# liftkit_data: the liftkit-pose format, Human3.6M geometry, synthetic data, samplers.
# Torch-free; HDF5 is private to this library.
add_library(liftkit_data
  array.cpp
  dataset_io.cpp
  natural_order.cpp
  text.cpp
  validate.cpp
  camera.cpp
  h36m.cpp
  synth.cpp synth_motion.cpp synth_blocks.cpp synth_actions.cpp
  sequence_set.cpp
  chunk_sampler.cpp
  bench_data.cpp
  predictions.cpp
  videopose3d_weights.cpp
  keypoints_2d.cpp
  reports.cpp
)
target_link_libraries(liftkit_data
  PUBLIC liftkit_core liftkit_include
  PRIVATE liftkit_warnings HDF5::HDF5 fmt::fmt nlohmann_json::nlohmann_json)
