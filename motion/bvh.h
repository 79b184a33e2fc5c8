// BVH motion files (Biovision hierarchy, what Blender, Maya, MotionBuilder and Unity import):
// the hierarchy + motion structure, a locale-independent writer, a reader for standard BVH
// (any channel order and count, End Site, CRLF, tabs, CMU-style files with many joints)
// and forward kinematics. Torch-free.
//
// Conventions (the common reading of the format, and Blender's): a joint's rotation channels
// compose in file order as intrinsic rotations, so "Zrotation Xrotation Yrotation" with
// angles (z, x, y) in degrees gives R_local = Rz(z) * Rx(x) * Ry(y). World transforms:
//   R_world[j] = R_world[parent] * R_local[j]
//   p_world[j] = p_world[parent] + R_world[parent] * (offset[j] + t[j])
// where t[j] = (Xposition, Yposition, Zposition) channels (zero when absent); for the root,
// p_world = offset + t and R_world = R_local.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace liftkit::motion {

enum class BvhChannel { Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation };
// "Xposition" ... "Zrotation", as written in CHANNELS lines.
std::string_view bvh_channel_name(BvhChannel channel);

// The deepest nesting of ROOT/JOINT blocks read or written (real skeletons: under 30 levels).
inline constexpr size_t kBvhMaxDepth = 1000;

struct BvhJoint {
  std::string name;
  int parent = -1;                           // index into BvhMotion::joints; -1 for the root
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // from the parent, file units
  std::vector<BvhChannel> channels;          // in file order (may be empty)
  std::optional<Eigen::Vector3d> end_site;   // the End Site's offset, when the joint has one
};

// The shortest frame time the reader accepts and the writer writes (1 MHz; shorter ones
// would print as 0 with the writer's six decimals).
inline constexpr double kMinFrameTimeS = 1e-6;

struct BvhMotion {
  std::vector<BvhJoint> joints;  // file (depth-first) order: a parent precedes its children
  double frame_time_s = 0.02;    // "Frame Time:", >= kMinFrameTimeS
  int64_t frames = 0;
  std::vector<double> values;    // [frames x channel_count()], row-major, file channel order

  int64_t channel_count() const;
  // Index of joint j's first channel within a frame's row.
  int64_t first_channel(size_t joint) const;
};

// World position and rotation of every joint in one frame (file axes and units).
struct BvhPose {
  std::vector<Eigen::Vector3d> position;
  std::vector<Eigen::Matrix3d> rotation;
};

// The text of a BVH file: HIERARCHY with tab indentation, MOTION, values with 6 decimals,
// independent of the C locale. Throws liftkit::Error ("BVH motion: ...") if `motion` is
// inconsistent: no joints, values.size() != frames x channel_count(), a parent not before its
// child or joints not in depth-first order, a name that is empty, repeated or not one word
// (whitespace, braces), a repeated channel, non-finite numbers, frame_time_s < 1e-6.
std::string format_bvh(const BvhMotion& motion);
// Writes format_bvh atomically (temp file, then rename); errors name `path`.
void write_bvh(const BvhMotion& motion, const std::string& path);

// Parses BVH text; `source` names it in errors: "SOURCE:LINE: expected ..., found ...".
// Never crashes on malformed input; throws liftkit::Error. Keywords and channel names match
// case-insensitively; LF, CRLF or CR line ends, tabs or spaces, an optional UTF-8 BOM; several
// ROOTs (each with parent -1); joint names must be unique; at most kBvhMaxDepth nested joints.
// The motion is exactly frames x channel_count() finite numbers, wrapped across lines any way.
// Errors: "expected N values for M frames of K channels, found F" (at the last value's line) or
// "..., found more: 'X'"; bad numbers name the 0-based frame and channel.
BvhMotion parse_bvh(const std::string& text, const std::string& source);
// Reads and parses `path`; "PATH: cannot open: ..." / "PATH: cannot read: ..." otherwise.
BvhMotion read_bvh(const std::string& path);

// Forward kinematics of one frame, 0 <= frame < motion.frames (else liftkit::InternalError,
// as for values.size() != frames x channel_count()). End Sites are not included.
BvhPose pose_at(const BvhMotion& motion, int64_t frame);

}  // namespace liftkit::motion
