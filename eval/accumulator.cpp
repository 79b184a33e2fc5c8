// MetricAccumulator: per-window metric sums, one device-to-host transfer per window.
#include "eval/accumulator.h"

#include "core/error.h"
#include "data/h36m.h"
#include "eval/metrics.h"

namespace liftkit::eval {

void MetricAccumulator::begin_sequence(const std::string& subject, const std::string& action,
                                       const std::string& camera) {
  current_ = &groups_[data::action_group(action)];
  sequences_.push_back(SequenceSums{subject, action, camera, {}});
  last_pred_mm_ = torch::Tensor();
  last_target_mm_ = torch::Tensor();
}

void MetricAccumulator::add(const torch::Tensor& pred_m, const torch::Tensor& target_m) {
  LIFTKIT_ASSERT(current_ != nullptr, "MetricAccumulator::add before begin_sequence");
  TORCH_CHECK(pred_m.dim() == 3 && pred_m.size(0) >= 1 && pred_m.size(2) == 3,
              "MetricAccumulator::add: expected pred [W, J, 3] with W >= 1, got ",
              pred_m.sizes());
  TORCH_CHECK(pred_m.sizes() == target_m.sizes(), "MetricAccumulator::add: pred ",
              pred_m.sizes(), " and target ", target_m.sizes(), " differ in shape");
  TORCH_CHECK(!last_pred_mm_.defined() || last_pred_mm_.size(1) == pred_m.size(1),
              "MetricAccumulator::add: joint count changed within a sequence");

  // Per-frame errors in the model's dtype (float32: ~1e-4 mm on metre-scale poses; float64
  // ops are ~10x slower on the CPU), summed in float64 so long sums lose nothing.
  const auto pred = pred_m * 1000.0;  // [W, J, 3] mm
  const auto target = target_m.to(pred.device(), pred.scalar_type()) * 1000.0;
  const int64_t W = pred.size(0);
  auto sum = [](const torch::Tensor& per_frame) { return per_frame.to(torch::kFloat64).sum(); };

  std::vector<torch::Tensor> sums{sum(mpjpe_per_frame(pred, target))};
  int64_t velocities = 0;
  if (full_metrics_) {
    sums.push_back(sum(p_mpjpe_per_frame(pred, target)));
    sums.push_back(sum(n_mpjpe_per_frame(pred, target)));
    const bool continued = last_pred_mm_.defined();
    const auto vp = continued ? torch::cat({last_pred_mm_, pred}) : pred;  // [W (+1), J, 3]
    const auto vt = continued ? torch::cat({last_target_mm_, target}) : target;
    velocities = vp.size(0) - 1;
    sums.push_back(velocities > 0 ? sum(velocity_error_per_frame(vp, vt))
                                  : torch::zeros({}, pred.options().dtype(torch::kFloat64)));
    last_pred_mm_ = pred.narrow(0, W - 1, 1).clone();  // not a view: frees the window
    last_target_mm_ = target.narrow(0, W - 1, 1).clone();
  }

  const auto host = torch::stack(sums).cpu();  // one synchronisation per window
  const auto v = host.accessor<double, 1>();
  GroupSums window;
  window.frames = W;
  window.mpjpe_mm = v[0];
  if (full_metrics_) {
    window.p_mpjpe_mm = v[1];
    window.n_mpjpe_mm = v[2];
    window.mpjve_mm = v[3];
    window.velocity_frames = velocities;
  }
  record(window);
}

void MetricAccumulator::record(const GroupSums& window) {
  *current_ += window;
  sequences_.back().sums += window;
}

void MetricAccumulator::add_trajectory(const torch::Tensor& pred_pose_m, const torch::Tensor& target_pose_m,
                                       const torch::Tensor& pred_root_m, const torch::Tensor& target_root_m) {
  LIFTKIT_ASSERT(current_ != nullptr, "MetricAccumulator::add_trajectory before begin_sequence");
  TORCH_CHECK(pred_root_m.dim() == 3 && pred_root_m.size(1) == 1 && pred_root_m.size(2) == 3 &&
                  pred_root_m.sizes() == target_root_m.sizes() && pred_pose_m.size(0) == pred_root_m.size(0) &&
                  pred_pose_m.sizes() == target_pose_m.sizes(),
              "MetricAccumulator::add_trajectory: expected poses [W, J, 3] and roots [W, 1, 3], got ",
              pred_pose_m.sizes(), ", ", target_pose_m.sizes(), ", ", pred_root_m.sizes(), ", ", target_root_m.sizes());
  const auto dev = pred_pose_m.device();
  const auto tr = target_root_m.to(dev, pred_root_m.scalar_type());
  const auto root = (pred_root_m - tr).norm(2, {-1}).to(torch::kFloat64).sum() * 1000.0;
  const auto absolute =
      mpjpe_per_frame((pred_pose_m + pred_root_m) * 1000.0,
                      (target_pose_m.to(dev, pred_pose_m.scalar_type()) + tr) * 1000.0)
          .to(torch::kFloat64)
          .sum();
  const auto host = torch::stack({root, absolute}).cpu();
  const auto v = host.accessor<double, 1>();
  GroupSums window;
  window.root_frames = pred_root_m.size(0);
  window.root_mm = v[0];
  window.absolute_mm = v[1];
  record(window);
}

}  // namespace liftkit::eval
