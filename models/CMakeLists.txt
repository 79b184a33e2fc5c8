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
)
target_link_libraries(liftkit_models PUBLIC liftkit_model_options liftkit_data liftkit_include PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_models)
