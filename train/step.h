// What `train` and `bench train` share: the data split and chunking a config asks for, the
// MPJPE loss, and one training step (forward, MPJPE, backward, fused Adam).
#pragma once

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

// MPJPE loss: mean over B, T, J of the Euclidean distance, in the input unit.
// predicted, target: [B, T, J, 3].
torch::Tensor mpjpe_loss(const torch::Tensor& predicted, const torch::Tensor& target);

// Wall time of a step's phases, ms (device synchronised before each reading).
struct StepTimes {
  double forward_ms = 0, backward_ms = 0, optimizer_ms = 0;
};

class GradientAllReduce;  // train/distributed.h

// One step on `batch` (inputs [B, T_in, J, 2], targets [B, T_out, J, 3], wrapped without a copy on
// the CPU): gradients set to none, backward, adam_step. Returns the loss in metres (of this
// batch: this rank's share in a data-parallel step). Fills `times` when given. With
// `gradients` (data-parallel training), the gradients are averaged over every rank's share
// of the global batch before the Adam step. With Precision::kBf16 the forward pass runs under
// models::ScopedPrecision (matmuls / convolutions in bfloat16); the loss, the parameters,
// their gradients and the Adam state stay float32.
double train_step(models::LiftingModel& model, torch::optim::Adam& optimizer, data::Batch& batch,
                  torch::Device device, StepTimes* times = nullptr, GradientAllReduce* gradients = nullptr,
                  models::Precision precision = models::Precision::kFp32);

}  // namespace liftkit::train
