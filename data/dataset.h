// The liftkit-pose dataset (HDF5, version 1) in memory, and its reader and writer.
// The on-disk layout is documented in docs/data-format.md.
#pragma once

#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "data/array.h"

namespace liftkit::data {

inline constexpr const char* kFormatName = "liftkit-pose";
inline constexpr int kFormatVersion = 1;

// Intrinsics and extrinsics of one camera, in Human3.6M's conventions.
struct Camera {
  std::string id;                               // e.g. "54138969"
  int res_w = 0, res_h = 0;                     // image size, pixels (1000 x 1002 typical)
  std::array<float, 2> focal_length{};          // pixels (~1145)
  std::array<float, 2> center{};                // principal point, pixels (~512, ~515)
  std::array<float, 3> radial_distortion{};     // k1, k2, k3
  std::array<float, 2> tangential_distortion{}; // p1, p2
  std::array<float, 4> orientation{};           // quaternion w,x,y,z rotating camera -> world
  std::array<float, 3> translation{};           // camera centre in world, metres
};

struct Skeleton {
  std::vector<std::string> joint_names;  // J names
  std::vector<int> parents;              // J entries, -1 for the root
  std::vector<int> joints_left;          // indices of left-side joints
  std::vector<int> joints_right;         // their right-side counterparts, same order
  int num_joints() const { return static_cast<int>(parents.size()); }
};

struct Action {
  std::vector<std::string> cameras;          // camera ids, order of keypoints_2d's first axis
  std::optional<FloatArray> positions_3d;    // [T, J, 3] world, metres (absent for 2D-only data)
  FloatArray keypoints_2d;                   // [C, T, J, 2] pixels
  std::optional<FloatArray> confidence_2d;   // [C, T, J] in [0, 1]
  int64_t num_frames() const { return keypoints_2d.rank() == 4 ? keypoints_2d.dim(1) : 0; }
};

struct Subject {
  std::map<std::string, Camera> cameras;     // by camera id
  std::map<std::string, Action> actions;     // by action name, e.g. "Walking 1"
};

// Orders names with numbers the way people count: "S1" < "S5" < "S9" < "S11".
struct NaturalLess {
  bool operator()(const std::string& a, const std::string& b) const;
};

struct Dataset {
  std::string layout = "h36m17";
  double fps = 50.0;
  Skeleton skeleton;
  std::map<std::string, Subject, NaturalLess> subjects;  // by name, e.g. "S1", in natural order
};

// Checks everything the reader checks (joint counts, ranks, cameras, finite values,
// 2D/3D lengths); `source` names the file in messages. Trims 2D and 3D to the shorter
// length (with a warning on stderr) when they differ by at most kMaxTrimFrames.
inline constexpr int64_t kMaxTrimFrames = 5;
void validate(Dataset& dataset, const std::string& source);

// Reads and validates; throws liftkit::Error naming the file and the HDF5 path.
Dataset read_dataset(const std::string& path);

// Validates, writes to "<path>.tmp-<pid>" and renames over `path`; nothing is left
// behind on failure.
void write_dataset(const Dataset& dataset, const std::string& path);

// Multi-line human summary: subjects, actions, cameras, frames, fps.
std::string summarize(const Dataset& dataset, const std::string& path);

}  // namespace liftkit::data
