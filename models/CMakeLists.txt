# liftkit_models: the model families behind one contract (models/model.h).
add_library(liftkit_models
  options.cpp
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
target_link_libraries(liftkit_models PUBLIC liftkit_data liftkit_include PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_models)
