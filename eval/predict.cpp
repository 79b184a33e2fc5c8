// predict_window and the mirroring used by test-time flip augmentation.
#include "eval/predict.h"

#include <string>

#include "core/error.h"

namespace liftkit::eval {

torch::Tensor mirror_permutation(int num_joints, const std::vector<int>& left,
                                 const std::vector<int>& right, torch::Device device) {
  if (left.size() != right.size())
    throw Error("skeleton: joints_left has " + std::to_string(left.size()) +
                " entries but joints_right has " + std::to_string(right.size()));
  std::vector<int64_t> perm(static_cast<size_t>(num_joints));
  for (int j = 0; j < num_joints; ++j) perm[static_cast<size_t>(j)] = j;
  for (size_t i = 0; i < left.size(); ++i) {
    const int l = left[i], r = right[i];
    if (l < 0 || r < 0 || l >= num_joints || r >= num_joints)
      throw Error("skeleton: left/right joint pair (" + std::to_string(l) + ", " +
                  std::to_string(r) + ") is outside 0.." + std::to_string(num_joints - 1));
    perm[static_cast<size_t>(l)] = r;
    perm[static_cast<size_t>(r)] = l;
  }
  return torch::tensor(perm, torch::kInt64).to(device);
}

torch::Tensor mirror_poses(const torch::Tensor& poses, const torch::Tensor& perm) {
  TORCH_CHECK(poses.dim() >= 2 && (poses.size(-1) == 2 || poses.size(-1) == 3),
              "mirror_poses: expected [..., J, 2|3], got ", poses.sizes());
  TORCH_CHECK(perm.dim() == 1 && perm.size(0) == poses.size(-2),
              "mirror_poses: permutation ", perm.sizes(), " does not match J = ", poses.size(-2));
  auto out = poses.index_select(-2, perm);  // a new tensor: safe to negate in place
  out.select(-1, 0).neg_();
  return out;
}

torch::Tensor predict_window(models::LiftingModel& model, const torch::Tensor& inputs,
                             const torch::Tensor& perm) {
  return predict_window(model, inputs, perm, perm);
}

torch::Tensor predict_window(models::LiftingModel& model, const torch::Tensor& inputs,
                             const torch::Tensor& perm, const torch::Tensor& out_perm) {
  const int64_t R = model->receptive_field();
  TORCH_CHECK(inputs.dim() == 3 && inputs.size(2) == 2 && inputs.size(0) >= R,
              "predict_window: expected inputs [T_in >= R = ", R, ", J, 2], got ", inputs.sizes());
  const int64_t T_out = inputs.size(0) - R + 1;
  const int64_t J_out = model->config().joints.num_joints_out;

  auto x = inputs.unsqueeze(0);  // [1, T_in, J, 2]
  const bool tta = perm.defined();
  if (tta) x = torch::cat({x, mirror_poses(x, perm)});  // [2, T_in, J, 2]
  // float32 even when the forward ran in bf16 (models::ScopedPrecision): TTA's mean and
  // the metrics stay in float.
  const auto y = model->forward(x).to(torch::kFloat);    // [B, T_out, J_out, 3]
  LIFTKIT_ASSERT(y.dim() == 4 && y.size(0) == x.size(0) && y.size(1) == T_out &&
                     y.size(2) == J_out && y.size(3) == 3,
                 "model output has shape " + std::string(c10::str(y.sizes())) +
                     ", expected [" + std::to_string(x.size(0)) + ", " +
                     std::to_string(T_out) + ", " + std::to_string(J_out) + ", 3]");
  if (!tta) return y[0];
  return (y[0] + mirror_poses(y[1], out_perm)) * 0.5;
}

torch::Tensor predict_sequence(models::LiftingModel& model, const torch::Tensor& keypoints, bool tta,
                               int64_t window_frames) {
  const auto& joints = model->config().joints;
  TORCH_CHECK(keypoints.dim() == 3 && keypoints.size(0) >= 1 && keypoints.size(1) == joints.num_joints_in &&
                  keypoints.size(2) == 2,
              "predict_sequence: expected keypoints [T >= 1, ", joints.num_joints_in, ", 2], got ", keypoints.sizes());
  TORCH_CHECK(window_frames >= 1, "predict_sequence: window_frames must be >= 1");
  const torch::Device device = model->parameters().front().device();
  const int64_t T = keypoints.size(0), R = model->receptive_field();
  const int64_t before = model->pad() + model->causal_shift();
  // Padded frame i shows input frame clamp(i - before, 0, T - 1).
  const auto index = torch::clamp(torch::arange(T + R - 1, torch::kInt64) - before, 0, T - 1);
  const auto padded = keypoints.to(device, torch::kFloat32).index_select(0, index.to(device));
  const auto perm = tta ? mirror_permutation(static_cast<int>(joints.num_joints_in), joints.joints_left,
                                             joints.joints_right, device)
                        : torch::Tensor();
  // A model with other output joints than input joints (a trajectory model's single root)
  // mirrors its outputs by negating x only.
  const auto out_perm = !perm.defined() || joints.num_joints_out == joints.num_joints_in
                            ? perm
                            : torch::arange(joints.num_joints_out, torch::dtype(torch::kInt64).device(device));
  const bool was_training = model->is_training();
  model->eval();
  std::vector<torch::Tensor> parts;
  {
    c10::InferenceMode no_autograd;
    for (int64_t start = 0; start < T; start += window_frames) {
      const int64_t w = std::min(window_frames, T - start);
      parts.push_back(predict_window(model, padded.narrow(0, start, w + R - 1), perm, out_perm).to(torch::kCPU));
    }
  }
  model->train(was_training);
  return torch::cat(parts);  // [T, J_out, 3]
}

}  // namespace liftkit::eval
