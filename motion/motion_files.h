// 3D joint positions from liftkit's files for `liftkit bvh`: a liftkit-pose file's
// positions_3d (world, Z up) or the predictions_3d of `liftkit eval --save-predictions` /
// `liftkit infer --save-3d` (camera frame, y down). Torch-free.
#pragma once

#include <string>

#include "data/array.h"
#include "motion/bvh_solve.h"

namespace liftkit::motion {

struct PositionsSource {
  data::FloatArray positions;  // [T, 17, 3] metres
  PositionFrame frame = PositionFrame::WorldZUp;
  double fps = 50.0;
  std::string description;     // "S9 / Walking 1 / camera 54138969"
  // A predictions file with root_3d (a trajectory model's): positions are absolute, pose +
  // root, in the camera frame; false: root-relative.
  bool has_trajectory = false;
};

// subject/action may be empty when the file holds exactly one; camera (predictions only) may
// be empty when the action has one camera. Throws liftkit::UsageError listing what the file
// holds when a choice is missing or unknown, liftkit::Error for unreadable files.
PositionsSource load_positions(const std::string& path, const std::string& subject, const std::string& action,
                               const std::string& camera);

}  // namespace liftkit::motion
