// The Human3.6M 17-joint layout, its public camera parameters, and action naming.
#pragma once

#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

// 17 joints: Hip, RHip, RKnee, RFoot, LHip, LKnee, LFoot, Spine, Thorax, Neck/Nose, Head,
// LShoulder, LElbow, LWrist, RShoulder, RElbow, RWrist.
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
