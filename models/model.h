// The lifting-model contract shared by every family, the family table and checkpoints.
// forward([B, T, J_in, 2]) -> [B, T - R + 1, J_out, 3], R = receptive_field() = past + 1 + future.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "data/dataset.h"
#include "models/options.h"

namespace liftkit::models {

// Which structure to build: Dense runs sequences of any length T >= R (evaluation);
// Training takes exactly R frames per sample and predicts training_output_frames() of them.
// Both variants of a family register identical parameter names and shapes.
enum class Variant { Dense, Training };

// Frames of context an output frame needs: output frame t sees input frames
// [t - past, t + future]. VideoPose3D 27f: 13 and 13; causal: 26 and 0.
struct TemporalGeometry {
  int64_t past = 0;
  int64_t future = 0;
  int64_t receptive_field() const { return past + 1 + future; }
  // Whether `inner`'s window lies within this one's (no more past, no more future): a model of
  // `inner`'s geometry can read this one's windows, cropped (crop_window).
  bool covers(const TemporalGeometry& inner) const { return inner.past <= past && inner.future <= future; }
  // The centre frame of an odd receptive field R: (R - 1) / 2 frames each side.
  static TemporalGeometry centred(int64_t receptive_field) {
    return {(receptive_field - 1) / 2, (receptive_field - 1) / 2};
  }
};

class LiftingModelImpl : public torch::nn::Module {
 public:
  // x: [B, T, J_in, 2] normalised screen coordinates -> [B, T - R + 1, J_out, 3] metres,
  // root-relative, camera frame. The Training variant requires T == R.
  virtual torch::Tensor forward(torch::Tensor x) = 0;
  virtual TemporalGeometry geometry() const = 0;
  // Output frames of one training sample (the Training variant's T - R + 1).
  virtual int64_t training_output_frames() const { return 1; }
  virtual void set_bn_momentum(double momentum) = 0;
  virtual const ModelConfig& config() const = 0;

  int64_t receptive_field() const { return geometry().receptive_field(); }
  // The sampler's view of geometry(): `pad` frames each side, window shifted left by
  // causal_shift (past = pad + causal_shift, future = pad - causal_shift).
  int64_t pad() const { return (geometry().past + geometry().future) / 2; }
  int64_t causal_shift() const { return (geometry().past - geometry().future) / 2; }
};
TORCH_MODULE(LiftingModel);

// The part of a window of `outer`'s geometry that a model of `inner`'s geometry needs
// (inner sees no more past or future than outer): x [B, T, ...] -> [B, T - dropped, ...],
// a view along dimension `dim`.
torch::Tensor crop_window(const torch::Tensor& x, const models::TemporalGeometry& outer,
                          const models::TemporalGeometry& inner, int64_t dim = 1);

// Builds a model of cfg's family; throws liftkit::UsageError for find_config_problem's answer.
LiftingModel make_model(const ModelConfig& cfg, Variant variant);

// One line on what a family is, for `liftkit models` and errors.
std::string family_summary(const std::string& family);

// Whether the family's Dense variant runs one R-frame window per output frame (a
// single-frame network slid over the sequence: graph_attention) rather than one network
// over the whole sequence. Exports of such a family take [B, R, J, 2] windows.
bool evaluated_by_window(const std::string& family);

int64_t count_parameters(const torch::nn::Module& module);

// "cpu", "cuda" or "cuda:N" (the --device option); CUDA only when this LibTorch build has a
// usable device. Throws liftkit::UsageError otherwise.
torch::Device parse_device(const std::string& name);

// Analytic multiply-add count x2 of one training sample's forward pass (Training variant;
// a training step costs ~3x this: forward + backward), per output frame.
double training_flops_per_frame(const ModelConfig& cfg);
// Same for the Dense variant on a long sequence (per output frame, amortised).
double dense_flops_per_frame(const ModelConfig& cfg);

// The nested archive under which a checkpoint holds a trajectory model (the same keys as the
// pose model's, inside it): written by train/checkpoint.h, read by eval and export.
inline constexpr const char* kTrajectoryArchive = "trajectory";

// Checkpoint helpers: the model's weights, family, options and joint layout under
// "model/..." keys of an archive, so either variant can be rebuilt from a checkpoint.
// Checkpoints written before the family options existed (VideoPose3D only) still read.
void write_model(torch::serialize::OutputArchive& archive, LiftingModel& model);
ModelConfig read_model_config(torch::serialize::InputArchive& archive);
void read_model_weights(torch::serialize::InputArchive& archive, LiftingModel& model);

// The joint layout of a dataset's skeleton (models receive it from the data): J joints in
// and out, parents, left/right pairs.
JointLayout joint_layout(const data::Skeleton& skeleton);

}  // namespace liftkit::models
