// ONNX export of a lifting model: the Dense network with BatchNorm folded into the
// convolutions and dropout removed, written with ONNX's protobuf API, checked by ONNX's
// checker and strict shape inference before it is written (docs/serving.md).
//   sequence families (videopose3d, gcn_attention):
//     keypoints_2d [batch, frames, J_in, 2] -> positions_3d [batch, frames - R + 1, J_out, 3]
//   window families (graph_attention): [batch, R, J_in, 2] -> [batch, 1, J_out, 3]
// Only operators TensorRT's ONNX parser takes (kAllowedOps): no Gather, Loop, If, Scan,
// ScatterND or NonZero; --tta mirrors with constant MatMuls.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "models/model.h"

namespace liftkit::exporting {

constexpr int64_t kMinOpset = 13, kMaxOpset = 17;
constexpr const char* kInputName = "keypoints_2d";
constexpr const char* kOutputName = "positions_3d";
constexpr const char* kRootOutputName = "root_3d";  // a trajectory model's output, when exported

struct OnnxOptions {
  int64_t opset = 13;
  bool tta = false;  // bake flip test-time augmentation into the graph
};

// A graph input or output as declared: -1 marks a dynamic axis (named in dim_names).
struct OnnxTensor {
  std::string name;
  std::vector<int64_t> dims;
  std::vector<std::string> dim_names;  // "" for fixed axes
};

struct OnnxModel {
  std::string bytes;  // the serialised ModelProto
  std::string family;
  bool window = false;  // window model: [B, R, J, 2] -> [B, 1, J, 3]
  std::vector<OnnxTensor> inputs, outputs;
  std::vector<std::pair<std::string, std::string>> metadata;  // metadata_props, in order
  std::vector<std::string> op_types;                          // distinct, sorted
};

// The operators an exported graph may contain.
const std::vector<std::string>& allowed_ops();
// Families with an exporter, in table order. A family of models::model_families() missing
// here cannot be exported (export_onnx says so, and the tests fail).
std::vector<std::string> exportable_families();
// Whether `family` is exported as a window model.
bool is_window_family(const std::string& family);

// Exports a Dense model (models::Variant::Dense, any device). Throws liftkit::UsageError for
// options out of range and liftkit::Error saying why a model cannot be exported (no
// exporter for its family, --tta without a mirror layout, non-finite weights, a graph that
// fails ONNX's checker).
// With `trajectory` (a Dense trajectory model beside `model`), the graph has a second output
// root_3d [B, T_out, 1, 3] (metres, camera frame: add it to positions_3d for absolute
// positions), from the same input cropped to the trajectory model's window, TTA as the pose
// output; the metadata says so (liftkit.outputs, liftkit.trajectory).
OnnxModel export_onnx(models::LiftingModel& model, const OnnxOptions& options,
                      models::LiftingModel* trajectory = nullptr);

// Loads a checkpoint's Dense model (and trajectory model, when it has one) and exports it;
// errors name the checkpoint.
OnnxModel export_checkpoint(const std::string& checkpoint_path, const OnnxOptions& options);

// Writes the model atomically (temp file, then rename).
void write_onnx(const OnnxModel& model, const std::string& path);

}  // namespace liftkit::exporting
