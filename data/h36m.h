// The Human3.6M 17-joint layout, its public camera parameters, and action naming.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

// The 17-joint layout's indices and parents, for code that names joints ("h36m17").
namespace h36m {
// clang-format off
enum Joint : int {
  kHip, kRHip, kRKnee, kRFoot, kLHip, kLKnee, kLFoot, kSpine, kThorax, kNeck, kHead,
  kLShoulder, kLElbow, kLWrist, kRShoulder, kRElbow, kRWrist, kJointCount
};
// clang-format on
inline constexpr std::array<int, kJointCount> kParents = {-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15};
}  // namespace h36m

// 17 joints (h36m::Joint): Hip, RHip, RKnee, RFoot, LHip, LKnee, LFoot, Spine, Thorax,
// Neck/Nose, Head, LShoulder, LElbow, LWrist, RShoulder, RElbow, RWrist.
Skeleton h36m17_skeleton();

// "S1", "S5", "S6", "S7", "S8", "S9", "S11".
std::vector<std::string> h36m_subjects();

// The 4 cameras of one subject (shared intrinsics, per-subject extrinsics), as published
// in VideoPose3D's h36m_dataset.py. Throws liftkit::Error for an unknown subject.
std::vector<Camera> h36m_cameras(const std::string& subject);

// The 15 action types in the order papers tabulate them ("Directions", "Discussion",
// "Eating", "Greeting", "Phoning", "Photo", "Posing", "Purchases", "Sitting",
// "SittingDown", "Smoking", "Waiting", "WalkDog", "Walking", "WalkTogether").
std::vector<std::string> h36m_action_types();

// Short table headers in the same order ("Dir.", "Disc.", "Eat", "Greet", "Phone", ...).
std::vector<std::string> h36m_action_short_names();

// The action group: the text before the first space after any leading spaces
// ("Walking 1" -> "Walking", " Walking 1" -> "Walking").
std::string action_group(const std::string& action);

}  // namespace liftkit::data
