// What `train` and `bench train` share: the data split and chunking a config asks for, the
// MPJPE loss, and one training step (forward, MPJPE, backward, fused Adam).
#pragma once

#include <vector>

#include <torch/torch.h>

#include "data/sampler.h"
#include "models/model.h"
#include "models/precision.h"
#include "train/config.h"

namespace liftkit::train {

// The training split (subset, seed) or, with `test`, the validation split (whole sequences).
data::SplitOptions split_options(const RunConfig& config, bool test);

// Chunks of model.training_output_frames() output frames, padded for `model`'s temporal
// geometry, flipped and shuffled as the config says.
data::ChunkOptions chunk_options(const RunConfig& config, const models::LiftingModelImpl& model);

// Semi-supervision's unlabelled half: data.subjects_unlabeled's whole sequences, 2D only
// (their 3D, if any, is not read, so batches carry no targets), chunked as the labelled ones
// and shuffled by their own seed (train.seed + 3087: VideoPose3D's 4321 beside its 1234).
data::SplitOptions unlabeled_split_options(const RunConfig& config);
data::ChunkOptions unlabeled_chunk_options(const RunConfig& config, const models::LiftingModelImpl& model);

// MPJPE loss: mean over B, T, J of the Euclidean distance, in the input unit.
// predicted, target: [B, T, J, 3].
torch::Tensor mpjpe_loss(const torch::Tensor& predicted, const torch::Tensor& target);

// Wall time of a step's phases, ms (device synchronised before each reading).
struct StepTimes {
  double forward_ms = 0, backward_ms = 0, optimizer_ms = 0;
  double unlabeled_terms_ms = 0;  // of forward_ms: the projection and bone-length terms
};

class GradientAllReduce;  // train/distributed.h

// What a step trains beside the pose model (train/semi_supervised.h): the trajectory model
// and, in semi-supervised training, an unlabelled batch whose 2D goes through both models
// with the labelled batch (VideoPose3D's concatenated batch, so BatchNorm sees both halves).
struct StepExtras {
  models::LiftingModel trajectory{nullptr};  // Training variant; its window is cropped from the pose model's
  data::Batch* unlabeled = nullptr;          // inputs and cameras; nullptr: supervised only
  bool unlabeled_losses = false;             // false during train.warmup: the halves pass, only labelled losses count
  bool projection = true;                    // the 2D reprojection term
  bool bone_length = true;                   // the bone-length term
  bool linear_projection = false;
  std::vector<int> parents;                  // the skeleton, for bone lengths
};

// The extras of a run with a trajectory model: `trajectory` (Training variant) and the
// config's switches (projection, bone length, linear projection); the skeleton's parents for
// the bones. No unlabelled batch yet, and no unlabelled losses (the warm-up's state).
StepExtras step_extras(const RunConfig& config, models::LiftingModel trajectory, const std::vector<int>& parents);

// The terms of one step, each as its loss (NaN where the step had none).
struct StepLosses {
  double pose_m = 0;       // MPJPE of the labelled half, metres
  double trajectory = 0;   // 1/depth-weighted root error (dimensionless)
  double projection = 0;   // 2D reprojection MPJPE of the unlabelled half, normalised screen units
  double bone_m = 0;       // bone-length penalty, metres
};

// One step on `batch` (inputs [B, T_in, J, 2], targets [B, T_out, J, 3], wrapped without a copy on
// the CPU): gradients set to none, backward, adam_step. Returns the loss in metres (of this
// batch: this rank's share in a data-parallel step). Fills `times` when given. With
// `gradients` (data-parallel training), the gradients are averaged over every rank's share
// of the global batch before the Adam step. With Precision::kBf16 the forward pass runs under
// models::ScopedPrecision (matmuls / convolutions in bfloat16); the loss, the parameters,
// their gradients and the Adam state stay float32.
//
// With `extras`, the loss is the sum of the pose loss, the trajectory loss (targets
// batch.roots) and, with an unlabelled batch after warm-up, the projection and bone-length
// terms; `losses` gets each. Without it the step is exactly the pose-only step.
double train_step(models::LiftingModel& model, torch::optim::Adam& optimizer, data::Batch& batch,
                  torch::Device device, StepTimes* times = nullptr, GradientAllReduce* gradients = nullptr,
                  models::Precision precision = models::Precision::kFp32, const StepExtras* extras = nullptr,
                  StepLosses* losses = nullptr);

}  // namespace liftkit::train
