// 17 Human3.6M joint positions per frame -> a BVH animation of a 20-joint hierarchy
// (docs/bvh.md): local frames from the positions, rotations relative to the parent as
// intrinsic Z-X-Y Euler angles, unwrapped over time; OFFSETs from median bone lengths; the
// root trajectory kept; Y up. Torch-free.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "data/array.h"
#include "motion/bvh.h"

namespace liftkit::motion {

// The axes of the input positions.
enum class PositionFrame {
  WorldZUp,    // a liftkit-pose file's positions_3d (Human3.6M world: Z up)
  CameraYDown  // liftkit eval --save-predictions' predictions_3d (camera: x right, y down, z forward)
};

// The most frames --interp may insert between two input frames (the CLI and the library
// check the same bound; docs/bvh.md states it).
inline constexpr int64_t kMaxInterp = 1000;

struct BvhSolveOptions {
  double fps = 50.0;         // frames per second of the input
  double smooth = 0.0;       // p_t = a p_{t-1} + (1 - a) x_t on positions, 0 <= a < 1
  int64_t interp = 0;        // k frames inserted between each pair (rotations slerped)
  std::string units = "cm";  // "cm" | "m"
};

// How well one rotation serves a joint with several children (Hip, Thorax): the angle
// between each child bone as written and as in the input, over non-degenerate frames.
struct BvhSolveReport {
  double hip_residual_median_deg = 0, hip_residual_max_deg = 0;
  double thorax_residual_median_deg = 0, thorax_residual_max_deg = 0;
  int64_t degenerate_frames = 0;  // frames where some local frame was ill-defined (collinear limbs,
                                  // coincident joints) and a fallback stood in (docs/bvh.md)
};

// positions: [T, 17, 3] metres, Human3.6M joint order, in `frame` axes; T >= 1, finite.
// Throws liftkit::UsageError for bad options and liftkit::Error for bad positions.
BvhMotion positions_to_bvh(const data::FloatArray& positions, PositionFrame frame, const BvhSolveOptions& options,
                           BvhSolveReport* report = nullptr);

// The rotation (det +1) from `frame` axes to the BVH's (Y up, right-handed; docs/bvh.md):
// WorldZUp (x, y, z) -> (x, z, -y); CameraYDown (x, y, z) -> (x, -y, -z).
Eigen::Matrix3d bvh_axis_map(PositionFrame frame);

// The names of the 20 BVH joints, in file order.
const std::vector<std::string>& bvh_joint_names();

}  // namespace liftkit::motion
