// MPJPE, P-MPJPE, N-MPJPE and MPJVE on batches of poses; formulas follow VideoPose3D's
// loss.py so that numbers are comparable with published tables.
#include "eval/metrics.h"

namespace liftkit::eval {
namespace {

void check_poses(const torch::Tensor& pred, const torch::Tensor& target, const char* what) {
  TORCH_CHECK(pred.dim() >= 2 && pred.size(-1) == 3, what,
              ": expected poses [..., J, 3], got pred ", pred.sizes());
  TORCH_CHECK(pred.sizes() == target.sizes(), what, ": pred ", pred.sizes(),
              " and target ", target.sizes(), " differ in shape");
  TORCH_CHECK(pred.is_floating_point() && pred.scalar_type() == target.scalar_type(), what,
              ": expected floating-point tensors of one dtype, got ", pred.scalar_type(),
              " and ", target.scalar_type());
  TORCH_CHECK(pred.device() == target.device(), what, ": pred on ", pred.device(),
              ", target on ", target.device());
}

// Guards divisions by a pose's norm: a pose collapsed onto one point has no scale.
constexpr double kTinyNorm = 1e-12;

// Euclidean norm over a last axis of size 3: [..., 3] -> [...]. Written out because a
// reduction over a 3-wide innermost axis is ~5x slower on the CPU than three strided maps.
torch::Tensor norm3(const torch::Tensor& v) {
  return (v.select(-1, 0).square() + v.select(-1, 1).square() + v.select(-1, 2).square()).sqrt();
}

// Determinants of 3x3 matrices by cofactors: [N, 3, 3] -> [N]. Exact sign for rotations
// and reflections, and far cheaper than a batched LU for N ~ 4096.
torch::Tensor det3(const torch::Tensor& m) {
  auto e = [&](int64_t r, int64_t c) { return m.select(1, r).select(1, c); };
  return e(0, 0) * (e(1, 1) * e(2, 2) - e(1, 2) * e(2, 1)) -
         e(0, 1) * (e(1, 0) * e(2, 2) - e(1, 2) * e(2, 0)) +
         e(0, 2) * (e(1, 0) * e(2, 1) - e(1, 1) * e(2, 0));
}

}  // namespace

torch::Tensor mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target) {
  check_poses(pred, target, "mpjpe");
  return norm3(pred - target).mean(/*dim=*/-1);  // [..., J] -> [...]
}

torch::Tensor p_mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target) {
  check_poses(pred, target, "p_mpjpe");
  const int64_t J = pred.size(-2);
  auto leading = pred.sizes().slice(0, pred.dim() - 2).vec();
  const auto Y = pred.reshape({-1, J, 3});    // [N, J, 3]
  const auto X = target.reshape({-1, J, 3});  // [N, J, 3]

  const auto mu_x = X.mean(1, /*keepdim=*/true);  // [N, 1, 3]
  const auto mu_y = Y.mean(1, /*keepdim=*/true);
  const auto x0 = X - mu_x;
  const auto y0 = Y - mu_y;
  const auto norm_x = x0.square().sum({1, 2}, /*keepdim=*/true).sqrt().clamp_min(kTinyNorm);
  const auto norm_y = y0.square().sum({1, 2}, /*keepdim=*/true).sqrt().clamp_min(kTinyNorm);
  const auto xn = x0 / norm_x;  // unit Frobenius norm, so the scale below is well conditioned
  const auto yn = y0 / norm_y;

  // H = X^T Y = U S V^T; the best rotation applied to row vectors is R = V U^T.
  const auto H = torch::matmul(xn.transpose(1, 2), yn);  // [N, 3, 3]
  auto [U, S, Vh] = torch::linalg_svd(H, /*full_matrices=*/false);
  const auto V = Vh.transpose(1, 2);
  const auto Ut = U.transpose(1, 2);
  // det(R) < 0 means the optimum is a reflection: flip the last singular vector instead.
  // (sign(det) would give 0 for a degenerate det of exactly 0; treat that as a rotation.)
  const auto det = det3(torch::matmul(V, Ut));  // [N]
  auto d = torch::ones_like(S);                               // [N, 3]
  d.select(1, 2).copy_(torch::where(det < 0, -torch::ones_like(det), torch::ones_like(det)));
  const auto R = torch::matmul(V * d.unsqueeze(1), Ut);      // [N, 3, 3], det +1
  const auto trace = (S * d).sum(1).view({-1, 1, 1});        // [N, 1, 1]

  const auto scale = trace * norm_x / norm_y;                       // [N, 1, 1]
  const auto translation = mu_x - scale * torch::matmul(mu_y, R);   // [N, 1, 3]
  const auto aligned = scale * torch::matmul(Y, R) + translation;   // [N, J, 3]
  return mpjpe_per_frame(aligned, X).view(leading);
}

torch::Tensor n_mpjpe_per_frame(const torch::Tensor& pred, const torch::Tensor& target) {
  check_poses(pred, target, "n_mpjpe");
  const auto pp = pred.square().sum({-2, -1}, /*keepdim=*/true).clamp_min(kTinyNorm);  // [..., 1, 1]
  const auto pt = (pred * target).sum({-2, -1}, /*keepdim=*/true);
  return mpjpe_per_frame(pred * (pt / pp), target);
}

torch::Tensor velocity_error_per_frame(const torch::Tensor& pred, const torch::Tensor& target) {
  check_poses(pred, target, "velocity_error");
  TORCH_CHECK(pred.dim() >= 3, "velocity_error: expected [..., T, J, 3], got ", pred.sizes());
  const int64_t T = pred.size(-3);
  TORCH_CHECK(T >= 1, "velocity_error: expected T >= 1 frames, got ", pred.sizes());
  const auto v_pred = pred.narrow(-3, 1, T - 1) - pred.narrow(-3, 0, T - 1);      // [..., T-1, J, 3]
  const auto v_target = target.narrow(-3, 1, T - 1) - target.narrow(-3, 0, T - 1);
  return norm3(v_pred - v_target).mean(/*dim=*/-1);                                // [..., T-1]
}

torch::Tensor mpjpe(const torch::Tensor& pred, const torch::Tensor& target) {
  return mpjpe_per_frame(pred, target).mean();
}
torch::Tensor p_mpjpe(const torch::Tensor& pred, const torch::Tensor& target) {
  return p_mpjpe_per_frame(pred, target).mean();
}
torch::Tensor n_mpjpe(const torch::Tensor& pred, const torch::Tensor& target) {
  return n_mpjpe_per_frame(pred, target).mean();
}
torch::Tensor velocity_error(const torch::Tensor& pred, const torch::Tensor& target) {
  TORCH_CHECK(pred.dim() >= 3 && pred.size(-3) >= 2,
              "velocity_error: expected [..., T, J, 3] with T >= 2, got ", pred.sizes());
  return velocity_error_per_frame(pred, target).mean();
}

}  // namespace liftkit::eval
