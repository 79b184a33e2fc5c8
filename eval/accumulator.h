// Accumulates error sums per action group over the windows of whole sequences, so that
// evaluation memory never grows with the dataset.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "eval/report.h"

namespace liftkit::eval {

class MetricAccumulator {
 public:
  // full_metrics off: MPJPE only (cheap per-epoch validation).
  explicit MetricAccumulator(bool full_metrics = true) : full_metrics_(full_metrics) {}

  // Starts a sequence (one camera of one action of one subject); its errors go to the group
  // data::action_group(action) and to the sequence's own sums. Velocities are never taken
  // across sequences.
  void begin_sequence(const std::string& subject, const std::string& action, const std::string& camera);

  // The next W >= 1 frames of the current sequence, in metres, any floating dtype and
  // device; per-frame errors in that dtype, summed in float64, in millimetres. Windows must be
  // consecutive: the velocity across the boundary uses the previous window's last frame.
  // pred_m, target_m: [W, J, 3]
  void add(const torch::Tensor& pred_m, const torch::Tensor& target_m);

  // The same window's trajectory: the root error and the absolute (camera-frame) MPJPE of
  // pose + root against target + true root, metres in, mm summed.
  // pred_pose_m, target_pose_m: [W, J, 3]; pred_root_m, target_root_m: [W, 1, 3]
  void add_trajectory(const torch::Tensor& pred_pose_m, const torch::Tensor& target_pose_m,
                      const torch::Tensor& pred_root_m, const torch::Tensor& target_root_m);

  bool full_metrics() const { return full_metrics_; }
  const std::map<std::string, GroupSums>& groups() const { return groups_; }
  const std::vector<SequenceSums>& sequences() const { return sequences_; }

 private:
  bool full_metrics_;
  std::map<std::string, GroupSums> groups_;
  std::vector<SequenceSums> sequences_;
  GroupSums* current_ = nullptr;  // the current sequence's group

  void record(const GroupSums& window);  // into the group and the sequence
  torch::Tensor last_pred_mm_, last_target_mm_;  // [1, J, 3], undefined at a sequence start
};

}  // namespace liftkit::eval
