// Whole-sequence evaluation of a lifting model: every camera of every selected action
// through the Dense model (edge padded), in bounded windows, metrics summed per action group.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "data/dataset.h"
#include "data/predictions.h"
#include "data/sampler.h"
#include "eval/report.h"
#include "models/model.h"
#include "models/precision.h"

namespace liftkit::eval {

struct EvalOptions {
  std::vector<std::string> subjects{"S9", "S11"};  // the standard Human3.6M test subjects
  std::vector<std::string> action_prefixes;        // empty: every action
  bool tta = true;             // test-time flip augmentation
  bool full_metrics = true;    // false: MPJPE only (per-epoch validation)
  // Output frames per forward pass (input window = window_frames + R - 1). Bounds the
  // activation memory independently of the sequence length; results do not depend on it.
  int64_t window_frames = 4096;
  std::string device = "cpu";    // evaluate_checkpoint only: "cpu", "cuda" or "cuda:N"
  // The forward pass's matmuls and convolutions (models/precision.h); predictions are
  // converted to float32 before scoring, and the metrics are computed in float32/double.
  models::Precision precision = models::Precision::kFp32;
  std::string save_predictions;  // Dataset overloads only: HDF5 output path, "" for none
};

// Evaluates a prepared set as is (its subject/action selection was made by
// prepare_sequences; options.subjects, action_prefixes, device and save_predictions are
// not used). Runs on the device of the model's parameters, in eval mode under
// InferenceMode, and restores the model's training mode afterwards. When `predictions`
// is given, appends one record per (subject, action) with every camera's predictions and
// targets [C, T, J, 3] (camera frame, metres). Predictions are scored as the model
// outputs them (no re-centring), against root-relative targets, as VideoPose3D does.
// Throws liftkit::Error when the set has no 3D or its joint count is not the model's.
// With `trajectory` (a Dense trajectory model beside `model`, its window cropped from the
// pose model's), the report also has each group's root error and absolute MPJPE
// (EvalReport::trajectory), and the records hold root_3d and target_root_3d.
EvalReport evaluate(models::LiftingModel& model, const data::SequenceSet& set,
                    const EvalOptions& options,
                    std::vector<data::PredictionRecord>* predictions = nullptr,
                    models::LiftingModel* trajectory = nullptr);

// Evaluates options.subjects / action_prefixes of `dataset` (`source` names its file in
// errors), preparing one action at a time so that memory beyond `dataset` stays that of
// one action, and writes options.save_predictions when set. When `predictions` is given,
// the records are appended there instead and nothing is written (the caller writes them
// once it knows the results are worth keeping).
EvalReport evaluate(models::LiftingModel& model, const data::Dataset& dataset,
                    const EvalOptions& options, const std::string& source,
                    std::vector<data::PredictionRecord>* predictions = nullptr,
                    models::LiftingModel* trajectory = nullptr);

// Rebuilds the Dense model (and a trajectory model, when the checkpoint has one) from a
// checkpoint (a torch archive holding models::write_model's keys; other keys are ignored),
// moves it to options.device and evaluates it. Throws
// liftkit::Error naming the checkpoint when it cannot be read.
// `predictions` as for evaluate().
EvalReport evaluate_checkpoint(const std::string& checkpoint_path, const data::Dataset& dataset,
                               const EvalOptions& options, const std::string& source,
                               std::vector<data::PredictionRecord>* predictions = nullptr);

// Loads just the Dense model of a checkpoint onto `device`, in eval mode.
models::LiftingModel load_dense_model(const std::string& checkpoint_path, torch::Device device);

// The Dense pose model and, when the checkpoint has one, the Dense trajectory model
// (its "trajectory/" keys; null otherwise), on `device`, in eval mode.
struct DenseModels {
  models::LiftingModel pose{nullptr};
  models::LiftingModel trajectory{nullptr};
};
DenseModels load_dense_models(const std::string& checkpoint_path, torch::Device device);


}  // namespace liftkit::eval
