// The trajectory model's config and loss, the projection and the bone-length term (see
// semi_supervised.h).
#include "train/semi_supervised.h"

#include <fmt/format.h>

#include <cmath>

#include "core/error.h"

namespace liftkit::train {

torch::Tensor project_to_2d(const torch::Tensor& points, const torch::Tensor& intrinsics, bool linear) {
  TORCH_CHECK(points.dim() >= 2 && points.size(-1) == 3, "project_to_2d: points must be [B, ..., 3], got ",
              points.sizes());
  TORCH_CHECK(intrinsics.dim() == 2 && intrinsics.size(1) == 9 && intrinsics.size(0) == points.size(0),
              "project_to_2d: intrinsics must be [B = ", points.size(0), ", 9], got ", intrinsics.sizes());
  // [B, 9] -> [B, 1, ..., 1, 9], broadcasting over the points' middle dimensions.
  std::vector<int64_t> shape(static_cast<size_t>(points.dim()), 1);
  shape.front() = points.size(0);
  shape.back() = 9;
  const auto cam = intrinsics.to(points.scalar_type()).view(shape);
  const auto f = cam.narrow(-1, 0, 2), c = cam.narrow(-1, 2, 2);
  // Depths below 1 mm (a prediction at or behind the camera) are held at 1 mm, so 0 / 0 never
  // turns the loss NaN; such points project to the clamped border either way.
  const auto z = torch::clamp_min(points.narrow(-1, 2, 1), 1e-3);
  const auto xy = torch::clamp(points.narrow(-1, 0, 2) / z, -1.0, 1.0);
  if (linear) return f * xy + c;
  const auto k = cam.narrow(-1, 4, 3), p = cam.narrow(-1, 7, 2);
  const auto r2 = (xy * xy).sum(-1, /*keepdim=*/true);
  const auto radial = 1 + (k * torch::cat({r2, r2 * r2, r2 * r2 * r2}, -1)).sum(-1, true);
  const auto tan = (p * xy).sum(-1, true);
  return f * (xy * (radial + tan) + p * r2) + c;
}

torch::Tensor weighted_trajectory_loss(const torch::Tensor& predicted, const torch::Tensor& target) {
  TORCH_CHECK(predicted.dim() == 4 && predicted.size(2) == 1 && predicted.size(3) == 3 &&
                  predicted.sizes() == target.sizes(),
              "weighted_trajectory_loss: expected [B, T, 1, 3] twice, got ", predicted.sizes(), " and ",
              target.sizes());
  const auto w = 1.0 / target.select(-1, 2);  // [B, T, 1]
  return (w * (predicted - target).norm(2, {-1})).mean();
}

torch::Tensor bone_length_penalty(const torch::Tensor& labelled, const torch::Tensor& unlabelled,
                                  const std::vector<int>& parents) {
  TORCH_CHECK(labelled.dim() == 4 && unlabelled.dim() == 4 && labelled.size(2) == unlabelled.size(2) &&
                  labelled.size(2) == static_cast<int64_t>(parents.size()),
              "bone_length_penalty: expected [B, T, J, 3] poses with J = ", parents.size(), ", got ",
              labelled.sizes(), " and ", unlabelled.sizes());
  std::vector<int64_t> child, parent;
  for (size_t j = 0; j < parents.size(); ++j)
    if (parents[j] >= 0) {
      child.push_back(static_cast<int64_t>(j));
      parent.push_back(parents[j]);
    }
  TORCH_CHECK(!child.empty(), "bone_length_penalty: the skeleton has no bones");
  const auto device = labelled.device();
  const auto ci = torch::tensor(child).to(device), pi = torch::tensor(parent).to(device);
  auto lengths = [&](const torch::Tensor& poses) {  // [B, T, J, 3] -> [bones], mean over B and T
    return (poses.index_select(2, ci) - poses.index_select(2, pi)).norm(2, {-1}).mean(std::vector<int64_t>{0, 1});
  };
  return (lengths(labelled) - lengths(unlabelled)).abs().mean();
}

namespace {

// Filter widths of 3 whose product is `receptive_field` (27: 3,3,3), or empty.
std::vector<int64_t> widths_of_threes(int64_t receptive_field) {
  std::vector<int64_t> widths;
  while (receptive_field > 1 && receptive_field % 3 == 0) {
    widths.push_back(3);
    receptive_field /= 3;
  }
  if (receptive_field != 1 || widths.empty()) return {};
  return widths;
}

}  // namespace

models::ModelConfig trajectory_model_config(const RunConfig& config, const models::LiftingModelImpl& pose) {
  const models::ModelConfig& pose_cfg = pose.config();
  models::VideoPose3DOptions o;
  o.dropout = config.trajectory.dropout;
  o.channels = config.trajectory.channels;
  o.filter_widths = config.trajectory.filter_widths;
  std::visit(
      [&](const auto& p) {
        using P = std::decay_t<decltype(p)>;
        if (o.channels == 0) o.channels = std::max<int64_t>(16, p.channels / 4);
        if constexpr (std::is_same_v<P, models::VideoPose3DOptions>) {
          o.causal = p.causal;
          if (o.filter_widths.empty()) o.filter_widths = p.filter_widths;
        } else if constexpr (std::is_same_v<P, models::GraphAttentionOptions>) {
          if (o.filter_widths.empty()) o.filter_widths = p.filter_widths;
        }
      },
      pose_cfg.options);
  if (o.filter_widths.empty()) o.filter_widths = widths_of_threes(pose.receptive_field());
  if (o.filter_widths.empty())
    throw UsageError(fmt::format("the pose model's receptive field ({} frames) is not a power of 3: set "
                                 "trajectory.filter_widths",
                                 pose.receptive_field()));
  models::ModelConfig cfg;
  cfg.options = o;
  cfg.joints = pose_cfg.joints;
  cfg.joints.num_joints_out = 1;
  if (auto problem = models::find_config_problem(cfg))
    throw UsageError(fmt::format("trajectory.{} {}", problem->key, problem->message));
  // The trajectory model reads the pose model's windows: it may see less, never more.
  // (VideoPose3D's geometry: the product of the widths, all past when causal.)
  int64_t span = 1;
  for (int64_t w : o.filter_widths) span *= w;
  const models::TemporalGeometry g =
      o.causal ? models::TemporalGeometry{span - 1, 0} : models::TemporalGeometry::centred(span);
  const models::TemporalGeometry outer = pose.geometry();
  if (!outer.covers(g))
    throw UsageError(fmt::format("trajectory.filter_widths give {} past and {} future frames, more than the pose "
                                 "model's {} and {}: the trajectory model reads the pose model's windows",
                                 g.past, g.future, outer.past, outer.future));
  return cfg;
}

std::array<float, 3> mean_root(const data::SequenceSet& set, bool augment_flip) {
  LIFTKIT_ASSERT(!set.root_3d.empty(), "mean_root needs root positions");
  double sum[3] = {0, 0, 0};
  const size_t n = set.root_3d.size() / 3;
  for (size_t i = 0; i < n; ++i)
    for (int d = 0; d < 3; ++d) sum[d] += set.root_3d[i * 3 + d];
  std::array<float, 3> mean{};
  for (int d = 0; d < 3; ++d) mean[d] = static_cast<float>(sum[d] / static_cast<double>(n));
  if (augment_flip) mean[0] = 0.0f;
  return mean;
}

double mean_root_error_mm(const data::SequenceSet& set, const std::array<float, 3>& root) {
  LIFTKIT_ASSERT(!set.root_3d.empty(), "mean_root_error_mm needs root positions");
  const size_t n = set.root_3d.size() / 3;
  double sum = 0;
  for (size_t i = 0; i < n; ++i) {
    double d2 = 0;
    for (int d = 0; d < 3; ++d) d2 += std::pow(double(set.root_3d[i * 3 + d]) - root[d], 2);
    sum += std::sqrt(d2);
  }
  return 1000.0 * sum / static_cast<double>(n);
}

void set_output_bias(models::LiftingModel& trajectory, const std::array<float, 3>& root) {
  LIFTKIT_ASSERT(trajectory->config().joints.num_joints_out == 1, "a trajectory model has one output joint");
  torch::NoGradGuard no_grad;
  auto params = trajectory->named_parameters();
  torch::Tensor* bias = params.find("shrink.bias");
  LIFTKIT_ASSERT(bias != nullptr && bias->numel() == 3, "the trajectory model's output layer is 'shrink'");
  bias->copy_(torch::tensor({root[0], root[1], root[2]}).to(bias->device(), bias->scalar_type()));
}

}  // namespace liftkit::train
