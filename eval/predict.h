// One window of a sequence through a lifting model, with optional test-time flip
// augmentation (TTA): the mean of the prediction and the un-mirrored prediction of the
// mirrored input.
#pragma once

#include <vector>

#include <torch/torch.h>

#include "models/model.h"

namespace liftkit::eval {

// perm[j] = the mirror partner of joint j (j itself for joints on the midline), as an
// int64 tensor [J] on `device`. left[i] and right[i] are partners; indices must be < J.
torch::Tensor mirror_permutation(int num_joints, const std::vector<int>& left,
                                 const std::vector<int>& right, torch::Device device);

// A horizontal mirror: negate x and swap left/right joints (its own inverse).
// poses: [..., J, D] with D = 2 or 3, perm: [J] -> [..., J, D]
torch::Tensor mirror_poses(const torch::Tensor& poses, const torch::Tensor& perm);

// Runs `model` in its current mode; the caller sets eval mode and no-grad.
// With perm defined the input and its mirror go through as one batch of 2 and the
// result is (f(x) + mirror(f(mirror(x)))) / 2.
// inputs: [T_in, J_in, 2] on the model's device -> [T_in - R + 1, J_out, 3], float32 (also
// when the forward runs in bf16 under models::ScopedPrecision)
torch::Tensor predict_window(models::LiftingModel& model, const torch::Tensor& inputs,
                             const torch::Tensor& perm);
// The same with the output's own mirror permutation `out_perm` (a trajectory model's single
// output joint: [0], so its mirror only negates x).
torch::Tensor predict_window(models::LiftingModel& model, const torch::Tensor& inputs,
                             const torch::Tensor& perm, const torch::Tensor& out_perm);

// A whole sequence, as evaluation runs it: edge padded (pad + causal_shift frames repeated
// before, pad - causal_shift after), in windows of `window_frames` output frames, in eval mode
// without autograd, flip TTA when `tta` (the model's joint layout gives the pairs).
// keypoints: [T, J_in, 2] normalised screen coordinates (any device) -> [T, J_out, 3] on the CPU.
torch::Tensor predict_sequence(models::LiftingModel& model, const torch::Tensor& keypoints, bool tta,
                               int64_t window_frames = 4096);

}  // namespace liftkit::eval
