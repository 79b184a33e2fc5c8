// The family exporters behind export_onnx: each writes its Dense network into an OnnxGraph
// from the model's named weights, with BatchNorm folded and dropout gone. Internal to export/.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "export/onnx_graph.h"
#include "models/layers.h"
#include "models/model.h"

namespace liftkit::exporting {

// A model's weights by checkpoint name, on the CPU, and its BatchNorm layers as affine maps.
class ExportSource {
 public:
  explicit ExportSource(models::LiftingModel& model);
  const models::ModelConfig& config() const { return cfg_; }
  // Throws liftkit::Error when the model has no tensor of that name.
  const torch::Tensor& at(const std::string& name) const;
  bool has(const std::string& name) const { return tensors_.count(name) > 0; }
  // The BatchNorm1d module registered as `name` (e.g. "expand_bn") in inference form.
  models::BatchNormAffine bn(const std::string& name) const;
  const std::map<std::string, torch::Tensor>& tensors() const { return tensors_; }

 private:
  models::ModelConfig cfg_;
  std::map<std::string, torch::Tensor> tensors_;
  std::map<std::string, models::BatchNormAffine> bn_;
};

// x: the value of a [batch, T, J_in, 2] input -> the value of [batch, T - R + 1, J_out, 3]
// (window families: T = R).
using Emitter = std::string (*)(OnnxGraph& g, const ExportSource& src, const std::string& x);

// Families that models::evaluated_by_window are exported as [B, R, J, 2] -> [B, 1, J, 3].
struct FamilyExporter {
  const char* family;
  Emitter emit;
};

// One row per exportable family, in models::model_families() order.
const std::vector<FamilyExporter>& family_exporters();

}  // namespace liftkit::exporting
