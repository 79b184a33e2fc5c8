# liftkit_export: ONNX graphs of trained models (ONNX's protobuf API), Triton model
# repositories, VideoPose3D checkpoint import, and the ONNX Runtime runner used by tests
# and `liftkit bench export`.
find_package(Protobuf REQUIRED)  # before ONNX, whose targets link it
find_package(ONNX REQUIRED)
add_library(liftkit_export
  onnx_graph.cpp
  onnx_families.cpp
  onnx_export.cpp
  ort_runner.cpp
  bench_export.cpp
  triton_config.cpp
  videopose3d_import.cpp
  bvh.cpp
  bvh_solve.cpp
  motion_files.cpp
  infer.cpp
  viewer.cpp
)
target_link_libraries(liftkit_export
  PUBLIC liftkit_train liftkit_eval liftkit_models liftkit_data liftkit_core liftkit_include onnx onnx_proto protobuf::libprotobuf
         Eigen3::Eigen
  PRIVATE liftkit_warnings fmt::fmt nlohmann_json::nlohmann_json)
liftkit_use_torch(liftkit_export)

set(generated ${CMAKE_BINARY_DIR}/generated)
target_include_directories(liftkit_export PUBLIC ${generated})

# Triton's ModelConfig (the subset liftkit writes) as generated C++: config.pbtxt is printed
# and read back with protobuf's own TextFormat: generated/triton/model_config.pb.{h,cc}.
protobuf_generate(TARGET liftkit_export PROTOS triton/model_config.proto PROTOC_OUT_DIR ${generated})

# The VideoPose3D checkpoint reader travels inside the binary (python3 runs a temp copy).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/videopose3d_checkpoint.py LIFTKIT_VP3D_SCRIPT)
file(CONFIGURE OUTPUT ${generated}/export/videopose3d_checkpoint_script.h
     CONTENT "// Generated from export/videopose3d_checkpoint.py by export/CMakeLists.txt.\n#pragma once\nnamespace liftkit::exporting {\ninline constexpr const char* kVideoPose3DCheckpointScript = R\"LIFTKITPY(@LIFTKIT_VP3D_SCRIPT@)LIFTKITPY\";\n}\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/videopose3d_checkpoint.py)

# The ONNX Runtime runner (export/ort/run_onnx.js) is found in the source tree by default.
set_source_files_properties(ort_runner.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# import videopose3d reads the PyTorch pickle with this Python (python3-torch).
set_source_files_properties(videopose3d_import.cpp PROPERTIES
                            COMPILE_DEFINITIONS LIFTKIT_PYTHON="${Python3_EXECUTABLE}")

# The viewer page (export/viewer/viewer.html) travels inside the binary too.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.html LIFTKIT_VIEWER_TEMPLATE)
file(CONFIGURE OUTPUT ${generated}/export/viewer_template.h
     CONTENT "// Generated from export/viewer/viewer.html by export/CMakeLists.txt.\n#pragma once\nnamespace liftkit::exporting {\ninline constexpr const char* kViewerTemplate = R\"LIFTKITHTML(@LIFTKIT_VIEWER_TEMPLATE@)LIFTKITHTML\";\n}\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.html)
