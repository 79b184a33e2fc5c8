# liftkit_model_options: what a model is before it is built (models/options.h): each family's
# typed options and their one field list. Torch-free, so configs are read without LibTorch.
add_library(liftkit_model_options options.cpp)
target_link_libraries(liftkit_model_options PUBLIC liftkit_core liftkit_include PRIVATE liftkit_warnings fmt::fmt)

# liftkit_models: the model families behind one contract (models/model.h).
add_library(liftkit_models
  registry.cpp
  temporal_model.cpp
  graph_attention.cpp
  gcn_attention.cpp
  node_mixing.cpp
  dropout.cpp
  fused_bn.cpp
  sync_batch_norm.cpp
  conv_rows.cpp
  checkpoint.cpp
  device.cpp
  precision.cpp
  memory.cpp
)
target_link_libraries(liftkit_models PUBLIC liftkit_model_options liftkit_data liftkit_include PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_models)
# liftkit's own vectorised kernels without FMA contraction: with it, the bits of a training
# step depended on a buffer's address (a step repeated from the same state differed in 48
# of 300 runs; 0 of 300 without; docs/scaling.md, item 9). The AVX-512 clones then also
# round as the AVX2 and SSE2 ones do (as train/adam_kernel.cpp).
set_source_files_properties(fused_bn.cpp node_mixing.cpp dropout.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
