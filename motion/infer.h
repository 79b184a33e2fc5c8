// `liftkit infer`: the 2D keypoints of one video to an animation. AlphaPose's results JSON
// (or a 2D-only liftkit-pose file) -> Human3.6M joints, normalised by the image size as in
// training -> the Dense model over the whole sequence (edge padded, flip TTA) -> BVH, and
// optionally the 3D predictions (HDF5) and an HTML viewer. A checkpoint with a trajectory
// model gives the BVH root its camera-frame path (pose + trajectory), levelled on the floor
// the feet touch unless ground is off; without one the root stays in place (root-relative
// poses), and the report says so.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>

#include "motion/bvh_solve.h"
#include "motion/ground.h"

namespace liftkit::motion {

struct InferOptions {
  std::string checkpoint, keypoints, out;  // out: the .bvh to write
  int width = 0, height = 0;               // image size, pixels (AlphaPose input: required)
  double fps = 0;                          // 0: the dataset's, or 50 for AlphaPose
  double smooth = 0;
  int64_t interp = 0;
  std::string units = "cm";
  std::string save_3d, view;               // optional outputs
  int person = -1;                         // AlphaPose tracked idx; -1: highest score per frame
  double min_confidence = 0.3;             // AlphaPose keypoints below it are filled over time
  std::string subject, action, camera;     // liftkit-pose input
  std::string device = "cpu";
  std::string precision = "fp32";          // or "bf16": the forward in bfloat16 (models/precision.h)
  bool tta = true;
  // With a trajectory model in the checkpoint: level the motion on the floor its feet touch
  // (motion/ground.h); false keeps the camera's frame.
  bool ground = true;
};

struct InferReport {
  int64_t frames = 0;
  int64_t frames_missing = 0;  // frames without a detection, filled
  int64_t joints_filled = 0;   // joint values filled (low confidence or missing frames)
  BvhSolveReport solve;
  bool trajectory = false;  // the checkpoint had a trajectory model: the root moves
  GroundReport ground;
};

// Writes options.out (and save_3d / view when set), printing a short report to `log`.
// Throws liftkit::UsageError for missing choices (image size, subject/action/camera) and
// liftkit::Error for bad files; nothing half-written is left behind.
InferReport infer(const InferOptions& options, std::ostream& log);

}  // namespace liftkit::motion
