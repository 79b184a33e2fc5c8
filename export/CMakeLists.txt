# liftkit_export: ONNX graphs of trained models (ONNX's protobuf API), Triton model
# repositories, and the ONNX Runtime runner used by tests and `liftkit bench export`.
find_package(Protobuf REQUIRED)  # before ONNX, whose targets link it
find_package(ONNX REQUIRED)
add_library(liftkit_export
  onnx_graph.cpp
  onnx_families.cpp
  onnx_export.cpp
  ort_runner.cpp
  bench_export.cpp
  triton_config.cpp
)
target_link_libraries(liftkit_export
  PUBLIC liftkit_eval liftkit_models liftkit_data liftkit_core liftkit_include onnx onnx_proto protobuf::libprotobuf
  PRIVATE liftkit_warnings fmt::fmt nlohmann_json::nlohmann_json)
liftkit_use_torch(liftkit_export)

set(generated ${CMAKE_BINARY_DIR}/generated)
target_include_directories(liftkit_export PUBLIC ${generated})

# Triton's ModelConfig (the subset liftkit writes) as generated C++: config.pbtxt is printed
# and read back with protobuf's own TextFormat: generated/triton/model_config.pb.{h,cc}.
protobuf_generate(TARGET liftkit_export PROTOS triton/model_config.proto PROTOC_OUT_DIR ${generated})

# The ONNX Runtime runner (export/ort/run_onnx.js) is found in the source tree by default.
set_source_files_properties(ort_runner.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
