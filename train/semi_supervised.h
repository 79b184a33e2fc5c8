// VideoPose3D's other half (Pavllo et al., CVPR 2019, section 4): the trajectory model that
// regresses the root's camera-frame position, its 1/depth-weighted loss, and the losses of
// semi-supervised training by back-projection: the unlabelled half's predicted pose plus
// trajectory projected through its camera and compared with its 2D input, and the bone
// lengths of the unlabelled predictions held to the labelled ones'.
#pragma once

#include <array>
#include <vector>

#include <torch/torch.h>

#include "data/sampler.h"
#include "models/model.h"
#include "train/config.h"

namespace liftkit::train {

// Camera frame -> normalised screen coordinates with the intrinsics of
// data::normalized_intrinsics, as VideoPose3D's project_to_2d: x = clamp(X / Z, -1, 1),
// r2 = |x|^2, radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3, tan = p1 x + p2 y,
// x' = x (radial + tan) + [p1, p2] r2, result f x' + c. `linear`: f x + c (no distortion).
// Depths Z below 1 mm are held at 1 mm (a prediction behind the camera projects to the
// clamped border instead of dividing by zero).
// points: [B, ..., 3] metres (Z > 0), intrinsics: [B, 9] -> [B, ..., 2]
torch::Tensor project_to_2d(const torch::Tensor& points, const torch::Tensor& intrinsics, bool linear = false);

// VideoPose3D's trajectory loss: mean over frames of w * |predicted - target| (metres),
// w = 1 / the target's depth, so a far root's larger errors weigh as much as a near one's.
// predicted, target: [B, T, 1, 3] -> scalar
torch::Tensor weighted_trajectory_loss(const torch::Tensor& predicted, const torch::Tensor& target);

// The mean over bones of |mean bone length of `unlabelled` - that of `labelled`| (metres),
// each mean over samples and frames; bone j joins joint j and parents[j] (j >= 1, the root's
// parent -1 skipped). labelled: [B1, T, J, 3], unlabelled: [B2, T, J, 3] -> scalar
torch::Tensor bone_length_penalty(const torch::Tensor& labelled, const torch::Tensor& unlabelled,
                                  const std::vector<int>& parents);

// The trajectory model of a run: VideoPose3D with one output joint, the [trajectory] keys,
// defaults from the pose model (its receptive field as 3-wide layers, or its filter
// widths; a quarter of its channels, at least 16; causal when it is). Throws liftkit::UsageError when the trajectory
// model would see frames the pose model's windows do not hold (a wider past or future).
models::ModelConfig trajectory_model_config(const RunConfig& config, const models::LiftingModelImpl& pose);

// The mean camera-frame root position of `set` (metres; x = 0 with flip augmentation, whose
// mirrored copies average it out): where a trajectory model starts (set_output_bias).
std::array<float, 3> mean_root(const data::SequenceSet& set, bool augment_flip);

// The baseline a trajectory model must beat: the mean distance (mm) of `set`'s roots from `root`.
double mean_root_error_mm(const data::SequenceSet& set, const std::array<float, 3>& root);

// Sets the trajectory model's output bias (its last layer, "shrink.bias") to `root`, so it
// starts by predicting the mean training root instead of the camera's centre (VideoPose3D
// starts from zero; reaching a ~5 m depth from there takes thousands of Adam steps).
void set_output_bias(models::LiftingModel& trajectory, const std::array<float, 3>& root);

}  // namespace liftkit::train
