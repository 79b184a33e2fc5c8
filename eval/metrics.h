// The four Human3.6M error protocols as batched, device-agnostic tensor functions.
// Per-frame forms return one error per pose so callers can accumulate sums over long
// sequences; units are those of the inputs (liftkit's targets are metres: x1000 for mm).
#pragma once

#include <torch/torch.h>

namespace liftkit::eval {

// Protocol #1, MPJPE: mean over joints of the Euclidean distance, no alignment.
// pred, target: [..., J, 3] -> [...]
torch::Tensor mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target);

// Protocol #2, P-MPJPE: MPJPE after aligning each predicted pose to its target with the
// similarity transform (rotation, translation, uniform scale) that minimises the squared
// error; reflections are excluded (SVD with the last singular vector's sign flipped when
// det < 0), as in VideoPose3D's p_mpjpe.
// pred, target: [..., J, 3] -> [...]
torch::Tensor p_mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target);

// Protocol #3, N-MPJPE: MPJPE after scaling each predicted pose by
// s = sum(pred * target) / sum(pred * pred) (sums over its joints and coordinates), as in
// VideoPose3D's n_mpjpe. No translation or rotation.
// pred, target: [..., J, 3] -> [...]
torch::Tensor n_mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target);

// MPJVE: mean over joints of the norm of the difference between the first temporal
// differences of pred and target (units per frame).
// pred, target: [..., T, J, 3] with T >= 1 -> [..., T - 1]
torch::Tensor velocity_error_per_frame(const torch::Tensor& pred, const torch::Tensor& target);

// Means of the above over every frame: 0-dim tensors. velocity_error needs T >= 2.
// pred, target: [..., J, 3] ([..., T, J, 3] for velocity_error) -> []
torch::Tensor mpjpe(const torch::Tensor& pred, const torch::Tensor& target);
torch::Tensor p_mpjpe(const torch::Tensor& pred, const torch::Tensor& target);
torch::Tensor n_mpjpe(const torch::Tensor& pred, const torch::Tensor& target);
torch::Tensor velocity_error(const torch::Tensor& pred, const torch::Tensor& target);

}  // namespace liftkit::eval
