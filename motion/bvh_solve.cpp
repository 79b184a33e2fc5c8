// 17 Human3.6M joint positions -> a 20-joint BVH animation (see bvh_solve.h and docs/bvh.md):
// a rotation per joint from the positions (best fits at the Hip and the Thorax), relative to the
// parent, as Z-X-Y Euler angles unwrapped over time; OFFSETs from median bone lengths.
#include "motion/bvh_solve.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

#include "core/numbers.h"
#include "core/error.h"
#include "data/h36m.h"

namespace liftkit::motion {
namespace {

using Eigen::Matrix3d;
using Eigen::Quaterniond;
using Eigen::Vector3d;

// Human3.6M joints (kHip ... kRWrist) and their parents: data/h36m.h.
using namespace data::h36m;
constexpr int kH36mJoints = kJointCount;
constexpr int kNone = -1;

constexpr double kMinSin = 1e-3;     // below this sine (about 0.06 deg) two directions count as parallel
constexpr double kMinBone_m = 1e-6;  // shorter bones have no direction: coincident joints
constexpr double kChestShare = 0.5;  // Chest sits halfway from Spine to Thorax
constexpr double kUpArmShare = 0.5;  // LeftUpArm / RightUpArm halfway from the shoulder to the elbow
// Weight of the last frame's hinge axis against the new one (whose length is the sine of the bend):
// limbs bent well over 15 deg follow their hinge plane, nearly straight ones keep their twist.
constexpr double kHingePrior = 0.25;

// How a joint's world rotation follows from the positions (docs/bvh.md, "Local frames").
enum class Rule {
  Girdle,  // three children: the best-fit rotation of their rest offsets onto the frame's bones
  Hinge,   // one child: along the bone, twist from the limb's hinge axis (b - a) x (c - b)
  Lower,   // one child (knee, elbow): along the bone, twist from the parent's hinge axis
  Spine,   // one child: along the bone, twist from the mean of the hip and shoulder lines
  Parent   // the parent's rotation: inserted handles, and the joints that end in an End Site
};

// One BVH joint. Its OFFSET is `share` x the median length of the Human3.6M bone ending at
// `bone`, along `rest_dir` (for children of a Girdle, the data's median direction instead).
struct JointSpec {
  const char* name;
  int parent;  // BVH joint, kNone for the root
  int bone;    // Human3.6M joint at the end of the bone the OFFSET lies on (kNone: root)
  double share;
  Vector3d rest_dir;  // unit; along left (+-X) or up (+-Y) for every child of a one-child joint
  Rule rule;
  std::array<int, 4> ref;   // Human3.6M joints the rule reads: Hinge: a, b, c; Spine: two left-pointing
                            // lines (from, to, from, to); Girdle: up (from, to), left (from, to), two
                            // of its own bones, so that a rigid girdle carries the frame
  bool orient_like_parent;  // Hinge: at frame 0, point the hinge axis like the parent's same axis
  Vector3d end_site;        // End Site offset in units of the joint's bone length; zero: none
};

const Vector3d kLeft(1, 0, 0), kRight(-1, 0, 0), kUp(0, 1, 0), kDown(0, -1, 0), kZero(0, 0, 0);
const Vector3d kFootEnd(0, -0.15, 0.4), kHeadEnd(0, 0.4, 0), kLeftHandEnd(0.4, 0, 0), kRightHandEnd(-0.4, 0, 0);

// The hierarchy in file (depth-first) order; docs/bvh.md draws it.
// clang-format off
const std::array<JointSpec, 20> kJoints = {{
    {"Hip", kNone, kNone, 0, kZero, Rule::Girdle, {kHip, kSpine, kRHip, kLHip}, false, kZero},
    {"RightHip", 0, kRHip, 1, kRight, Rule::Hinge, {kRHip, kRKnee, kRFoot}, true, kZero},
    {"RightKnee", 1, kRKnee, 1, kDown, Rule::Lower, {}, false, kZero},
    {"RightAnkle", 2, kRFoot, 1, kDown, Rule::Parent, {}, false, kFootEnd},
    {"LeftHip", 0, kLHip, 1, kLeft, Rule::Hinge, {kLHip, kLKnee, kLFoot}, true, kZero},
    {"LeftKnee", 4, kLKnee, 1, kDown, Rule::Lower, {}, false, kZero},
    {"LeftAnkle", 5, kLFoot, 1, kDown, Rule::Parent, {}, false, kFootEnd},
    {"Spine", 0, kSpine, 1, kUp, Rule::Spine, {kRHip, kLHip, kRShoulder, kLShoulder}, false, kZero},
    {"Chest", 7, kThorax, kChestShare, kUp, Rule::Parent, {}, false, kZero},
    {"Thorax", 8, kThorax, 1 - kChestShare, kUp, Rule::Girdle, {kThorax, kNeck, kRShoulder, kLShoulder}, false, kZero},
    {"Neck", 9, kNeck, 1, kUp, Rule::Hinge, {kHead, kNeck, kThorax}, true, kZero},
    {"Head", 10, kHead, 1, kUp, Rule::Parent, {}, false, kHeadEnd},
    {"LeftShoulder", 9, kLShoulder, 1, kLeft, Rule::Hinge, {kLWrist, kLElbow, kLShoulder}, false, kZero},
    {"LeftUpArm", 12, kLElbow, kUpArmShare, kLeft, Rule::Parent, {}, false, kZero},
    {"LeftElbow", 13, kLElbow, 1 - kUpArmShare, kLeft, Rule::Lower, {}, false, kZero},
    {"LeftWrist", 14, kLWrist, 1, kLeft, Rule::Parent, {}, false, kLeftHandEnd},
    {"RightShoulder", 9, kRShoulder, 1, kRight, Rule::Hinge, {kRShoulder, kRElbow, kRWrist}, false, kZero},
    {"RightUpArm", 16, kRElbow, kUpArmShare, kRight, Rule::Parent, {}, false, kZero},
    {"RightElbow", 17, kRElbow, 1 - kUpArmShare, kRight, Rule::Lower, {}, false, kZero},
    {"RightWrist", 18, kRWrist, 1, kRight, Rule::Parent, {}, false, kRightHandEnd},
}};
// clang-format on
constexpr int kBvhJoints = 20;
constexpr int kBvhHip = 0, kBvhThorax = 9;  // the two Girdle joints

using Pose = std::array<Vector3d, kH36mJoints>;  // one frame, metres, BVH axes
using Rotations = std::array<Matrix3d, kBvhJoints>;

struct RestPose {
  std::array<Vector3d, kBvhJoints> offset_m, end_site_m;
};

// A frame of the output before Euler angles: root position and every joint's local rotation.
struct Keyframe {
  Vector3d root_m;
  std::array<Quaterniond, kBvhJoints> local;
};

const std::vector<std::vector<int>>& children() {
  static const std::vector<std::vector<int>> table = [] {
    std::vector<std::vector<int>> c(kBvhJoints);
    for (int j = 1; j < kBvhJoints; ++j) c[static_cast<size_t>(kJoints[j].parent)].push_back(j);
    return c;
  }();
  return table;
}

Vector3d bone_vector(const Pose& p, int bone) { return p[bone] - p[kParents[bone]]; }
Vector3d unit_or_zero(const Vector3d& v) { return v.norm() < kMinBone_m ? Vector3d::Zero() : v.normalized(); }
double angle_deg(const Vector3d& a, const Vector3d& b) { return std::atan2(a.cross(b).norm(), a.dot(b)) * kRadToDeg; }

double median(std::vector<double> v) {
  LIFTKIT_ASSERT(!v.empty(), "median of nothing");
  const size_t m = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(m), v.end());
  if (v.size() % 2) return v[m];
  return 0.5 * (v[m] + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(m)));
}

// ---------------------------------------------------------------- inputs

double units_per_metre(const BvhSolveOptions& o) {
  if (!(std::isfinite(o.fps) && o.fps > 0))
    throw UsageError(fmt::format("fps: expected a number > 0, found {}", o.fps));
  if (!(o.smooth >= 0 && o.smooth < 1))
    throw UsageError(fmt::format("smooth (--smooth): expected 0 <= a < 1, found {}", o.smooth));
  if (o.interp < 0 || o.interp > kMaxInterp)
    throw UsageError(fmt::format("interp (--interp): expected 0 to {} frames, found {}", kMaxInterp, o.interp));
  if (1.0 / o.fps / static_cast<double>(o.interp + 1) < 1e-6)
    throw UsageError(fmt::format("fps {} with interp {}: the frame time falls below 1 us", o.fps, o.interp));
  if (o.units == "cm") return 100;
  if (o.units == "m") return 1;
  throw UsageError(fmt::format("units: expected \"cm\" or \"m\", found \"{}\"", o.units));
}

// [T, 17, 3] in `frame` axes -> poses in BVH axes (still metres).
std::vector<Pose> read_positions(const data::FloatArray& positions, const Matrix3d& axes) {
  const auto& s = positions.shape;
  if (s.size() != 3 || s[0] < 1 || s[1] != kH36mJoints || s[2] != 3 ||
      static_cast<int64_t>(positions.values.size()) != positions.numel())
    throw Error("positions: expected [T, 17, 3] (T >= 1 frames of the Human3.6M joints, metres), found " +
                data::shape_string(s));
  std::vector<Pose> poses(static_cast<size_t>(s[0]));
  for (size_t t = 0; t < poses.size(); ++t)
    for (int j = 0; j < kH36mJoints; ++j) {
      const float* v = positions.data() + (t * kH36mJoints + static_cast<size_t>(j)) * 3;
      if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]))
        throw Error(fmt::format("positions: frame {} joint {}: expected finite values, found ({}, {}, {})", t, j, v[0],
                                v[1], v[2]));
      poses[t][j] = axes * Vector3d(v[0], v[1], v[2]);
    }
  return poses;
}

// p_t = a p_{t-1} + (1 - a) x_t, p_0 = x_0.
void smooth_positions(std::vector<Pose>& poses, double a) {
  for (size_t t = 1; t < poses.size(); ++t)
    for (int j = 0; j < kH36mJoints; ++j) poses[t][j] = a * poses[t - 1][j] + (1 - a) * poses[t][j];
}

// ---------------------------------------------------------------- frames

// `v` made orthogonal to the unit `axis` and normalised; none when that leaves less than kMinSin.
std::optional<Vector3d> perpendicular(const Vector3d& v, const Vector3d& axis) {
  const Vector3d p = v - v.dot(axis) * axis;
  if (p.norm() < kMinSin) return std::nullopt;
  return p.normalized();
}

// The rotation with column `axis` (0 left, 1 up) = `primary` and the other of the two = `twist`
// (both unit, orthogonal); column 2, forward, = left x up.
Matrix3d frame_from(int axis, const Vector3d& primary, const Vector3d& twist) {
  Matrix3d r;
  r.col(axis) = primary;
  r.col(1 - axis) = twist;
  r.col(2) = r.col(0).cross(r.col(1));
  return r;
}

// The Girdle's frame before the fit: up along ref[0] -> ref[1], left along ref[2] -> ref[3].
std::optional<Matrix3d> girdle_frame(const Pose& p, const JointSpec& s) {
  const Vector3d up = unit_or_zero(p[s.ref[1]] - p[s.ref[0]]);
  if (up.isZero()) return std::nullopt;
  const auto left = perpendicular(unit_or_zero(p[s.ref[3]] - p[s.ref[2]]), up);
  if (!left) return std::nullopt;
  return frame_from(1, up, *left);
}

// The rotation R minimising sum_c |R a_c - b_c|^2 for h = sum_c a_c b_c^T (Kabsch); none when the
// vectors span less than a plane.
std::optional<Matrix3d> best_rotation(const Matrix3d& h) {
  const Eigen::JacobiSVD<Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vector3d s = svd.singularValues();
  if (!(s(1) > kMinSin * s(0))) return std::nullopt;
  Matrix3d d = Matrix3d::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) d(2, 2) = -1;
  return svd.matrixV() * d * svd.matrixU().transpose();
}

// Rule::Girdle: the rest offsets of joint j's children fitted onto this frame's child bones,
// weighted by length (the fit minimises the children's position error).
std::optional<Matrix3d> girdle_rotation(const Pose& p, const RestPose& rest, int j) {
  Matrix3d h = Matrix3d::Zero();
  for (int c : children()[static_cast<size_t>(j)]) {
    const Vector3d v = bone_vector(p, kJoints[c].bone);
    if (v.norm() < kMinBone_m) return std::nullopt;
    h += rest.offset_m[c] * v.transpose();
  }
  return best_rotation(h);
}

// What fixes the twist about the bone, in the frame's other axis (`other`: 0 left, 1 up): the
// hinge axis (|.| = sine of the bend), the parent's hinge axis, or the mean left line.
Vector3d twist_reference(const Pose& p, const JointSpec& s, const Matrix3d& parent, int other) {
  const auto& r = s.ref;
  if (s.rule == Rule::Lower) return parent.col(other);
  if (s.rule == Rule::Hinge) return unit_or_zero(p[r[1]] - p[r[0]]).cross(unit_or_zero(p[r[2]] - p[r[1]]));
  return 0.5 * (unit_or_zero(p[r[1]] - p[r[0]]) + unit_or_zero(p[r[3]] - p[r[2]]));
}

// A hinge axis keeps its sign from the last frame (a limb that straightens and bends on keeps its
// axis) and leans on it by kHingePrior; at frame 0 it may take its sign from the parent's axis.
Vector3d oriented_hinge(Vector3d axis, const JointSpec& s, const Matrix3d& parent, const Matrix3d* previous,
                        int other) {
  if (axis.norm() < kMinSin) return axis;  // straight: left to the fallbacks
  if (previous) {
    const Vector3d last = previous->col(other);
    return (axis.dot(last) < 0 ? -axis : axis) + kHingePrior * last;
  }
  return s.orient_like_parent && axis.dot(parent.col(other)) < 0 ? -axis : axis;
}

// Rules Hinge, Lower and Spine: the rotation taking the child's rest direction onto its bone, the
// twist from twist_reference. When that is parallel to the bone, the previous frame's axis or the
// parent's axes stand in and `*exact` becomes false; no bone: none.
std::optional<Matrix3d> bone_rotation(const Pose& p, int j, const Matrix3d& parent, const Matrix3d* previous,
                                      bool* exact) {
  const JointSpec& s = kJoints[j];
  const JointSpec& child = kJoints[children()[static_cast<size_t>(j)].at(0)];
  const Vector3d bone = unit_or_zero(bone_vector(p, child.bone));
  if (bone.isZero()) return std::nullopt;
  const int axis = child.rest_dir.x() != 0 ? 0 : 1, other = 1 - axis;
  const Vector3d primary = child.rest_dir[axis] * bone;
  Vector3d reference = twist_reference(p, s, parent, other);
  if (s.rule == Rule::Hinge) reference = oriented_hinge(reference, s, parent, previous, other);
  std::optional<Vector3d> twist = perpendicular(reference, primary);
  if (!twist) {
    *exact = false;
    std::vector<Vector3d> hints = {parent.col(other), parent.col(axis), parent.col(2)};
    if (previous) hints.insert(hints.begin(), previous->col(other));
    for (const Vector3d& h : hints)
      if ((twist = perpendicular(h, primary))) break;
  }
  LIFTKIT_ASSERT(twist, "one of three orthogonal axes is off the bone");
  return frame_from(axis, primary, *twist);
}

// Every joint's world rotation in one frame, parents first; `previous` is the last frame's (null at
// frame 0). "The last frame" below means the joint's last local rotation on its parent's new one
// (whole-body turns do not count as change). Returns false when some joint fell back
// (docs/bvh.md, "Degenerate frames").
bool solve_frame(const Pose& p, const RestPose& rest, const Rotations* previous, Rotations& world) {
  bool exact = true;
  for (int j = 0; j < kBvhJoints; ++j) {
    const JointSpec& s = kJoints[j];
    const Matrix3d parent = s.parent == kNone ? Matrix3d::Identity() : world[s.parent];
    std::optional<Matrix3d> last;
    if (previous) {
      const Matrix3d parent_before = s.parent == kNone ? Matrix3d::Identity() : (*previous)[s.parent];
      last = parent * parent_before.transpose() * (*previous)[j];
    }
    std::optional<Matrix3d> r;
    if (s.rule == Rule::Parent)
      r = parent;
    else if (s.rule == Rule::Girdle)
      r = girdle_rotation(p, rest, j);
    else
      r = bone_rotation(p, j, parent, last ? &*last : nullptr, &exact);
    if (!r) exact = false;
    world[j] = r ? *r : last ? *last : parent;
  }
  return exact;
}

// ---------------------------------------------------------------- rest pose

// A Girdle's frame turned to have the bone into the girdle as up (left kept as near as possible).
std::optional<Matrix3d> parent_aligned(const Pose& p, const JointSpec& girdle, const Matrix3d& frame) {
  const Vector3d up = unit_or_zero(bone_vector(p, girdle.bone));
  const auto left = up.isZero() ? std::nullopt : perpendicular(frame.col(0), up);
  if (!left) return std::nullopt;
  return frame_from(1, up, *left);
}

// The rest directions of a Girdle's children: the component-wise medians over frames of their
// directions in girdle_frame (exact for a rigid girdle), turned by the mean rotation from that frame
// to parent_aligned (so that the rest girdle sits on its parent bone as it does on average); the
// table's rest_dir where no frame defines them.
std::vector<Vector3d> girdle_rest_directions(const std::vector<Pose>& poses, int g) {
  const JointSpec& girdle = kJoints[g];
  const std::vector<int>& kids = children()[static_cast<size_t>(g)];
  std::vector<std::array<std::vector<double>, 3>> xyz(kids.size());
  Matrix3d turn_sum = Matrix3d::Zero();
  for (const Pose& p : poses) {
    const auto f = girdle_frame(p, girdle);
    if (!f) continue;
    if (girdle.parent != kNone) {
      if (const auto a = parent_aligned(p, girdle, *f)) turn_sum += a->transpose() * *f;
    }
    for (size_t c = 0; c < kids.size(); ++c) {
      const Vector3d v = unit_or_zero(bone_vector(p, kJoints[kids[c]].bone));
      if (v.isZero()) continue;
      const Vector3d local = f->transpose() * v;
      for (int i = 0; i < 3; ++i) xyz[c][i].push_back(local[i]);
    }
  }
  const Matrix3d turn = best_rotation(turn_sum.transpose()).value_or(Matrix3d::Identity());
  std::vector<Vector3d> dirs;
  for (size_t c = 0; c < kids.size(); ++c) {
    Vector3d d = Vector3d::Zero();
    if (!xyz[c][0].empty()) d = Vector3d(median(xyz[c][0]), median(xyz[c][1]), median(xyz[c][2]));
    dirs.push_back(d.norm() < kMinSin ? kJoints[kids[c]].rest_dir : Vector3d(turn * d.normalized()));
  }
  return dirs;
}

// Every rest frame is the identity (left +X, up +Y, forward +Z); OFFSETs from median bone lengths.
RestPose rest_pose(const std::vector<Pose>& poses) {
  std::array<double, kH36mJoints> length_m{};
  for (int b = 1; b < kH36mJoints; ++b) {
    std::vector<double> l;
    for (const Pose& p : poses) l.push_back(bone_vector(p, b).norm());
    length_m[b] = median(std::move(l));
  }
  RestPose rest;
  for (int j = 0; j < kBvhJoints; ++j) {
    const JointSpec& s = kJoints[j];
    const double length = s.bone == kNone ? 0.0 : length_m[s.bone];
    rest.offset_m[j] = s.share * length * s.rest_dir;
    rest.end_site_m[j] = length * s.end_site;
  }
  for (int g : {kBvhHip, kBvhThorax}) {
    const std::vector<Vector3d> dirs = girdle_rest_directions(poses, g);
    for (size_t c = 0; c < dirs.size(); ++c) {
      Vector3d& offset = rest.offset_m[children()[static_cast<size_t>(g)][c]];
      offset = offset.norm() * dirs[c];
    }
  }
  return rest;
}

// ---------------------------------------------------------------- motion

std::vector<Keyframe> keyframes(const std::vector<Pose>& poses, const std::vector<Rotations>& world) {
  std::vector<Keyframe> keys(poses.size());
  for (size_t t = 0; t < poses.size(); ++t) {
    keys[t].root_m = poses[t][kHip];
    for (int j = 0; j < kBvhJoints; ++j) {
      const int parent = kJoints[j].parent;
      const Matrix3d local = parent == kNone ? world[t][j] : world[t][parent].transpose() * world[t][j];
      keys[t].local[j] = Quaterniond(local);
    }
  }
  return keys;
}

// k frames between each pair: rotations slerped (shortest path), the root position linearly.
std::vector<Keyframe> interpolate(const std::vector<Keyframe>& keys, int64_t k) {
  if (k == 0) return keys;
  std::vector<Keyframe> out;
  out.reserve((keys.size() - 1) * static_cast<size_t>(k + 1) + 1);
  for (size_t t = 0; t + 1 < keys.size(); ++t)
    for (int64_t i = 0; i <= k; ++i) {
      const double u = static_cast<double>(i) / static_cast<double>(k + 1);
      Keyframe f;
      f.root_m = (1 - u) * keys[t].root_m + u * keys[t + 1].root_m;
      for (int j = 0; j < kBvhJoints; ++j) f.local[j] = keys[t].local[j].slerp(u, keys[t + 1].local[j]);
      out.push_back(f);
    }
  out.push_back(keys.back());
  return out;
}

// (z, x, y) in degrees with r = Rz(z) Rx(x) Ry(y): of the two solutions, each shifted by multiples
// of 360, the one nearest `previous`; without one, the solution with x in [-90, 90]. At gimbal lock
// (x = +-90) y keeps its previous value.
Vector3d euler_zxy_deg(const Matrix3d& r, const Vector3d* previous) {
  const double x = std::atan2(r(2, 1), std::hypot(r(2, 0), r(2, 2)));
  double z, y;
  if (std::hypot(r(2, 0), r(2, 2)) < 1e-9) {
    y = previous ? (*previous)[2] / kRadToDeg : 0.0;
    const double zy = std::atan2(r(1, 0), r(0, 0));  // z + y at x = +90, z - y at x = -90
    z = r(2, 1) > 0 ? zy - y : zy + y;
  } else {
    z = std::atan2(-r(0, 1), r(1, 1));
    y = std::atan2(-r(2, 0), r(2, 2));
  }
  const Vector3d first = Vector3d(z, x, y) * kRadToDeg;
  if (!previous) return first;
  const auto near = [&](Vector3d e) {
    for (int i = 0; i < 3; ++i) e[i] += 360 * std::round(((*previous)[i] - e[i]) / 360);
    return e;
  };
  const Vector3d a = near(first), b = near(first + Vector3d(180, 180 - 2 * first[1], 180));
  return (a - *previous).cwiseAbs().sum() <= (b - *previous).cwiseAbs().sum() ? a : b;
}

// Rows of [frames x 63]: root Xposition Yposition Zposition, then (z, x, y) per joint.
std::vector<double> channel_values(const std::vector<Keyframe>& frames, double scale) {
  std::vector<double> values;
  values.reserve(frames.size() * (3 + 3 * kBvhJoints));
  std::array<Vector3d, kBvhJoints> last;
  for (size_t f = 0; f < frames.size(); ++f) {
    for (int i = 0; i < 3; ++i) values.push_back(frames[f].root_m[i] * scale);
    for (int j = 0; j < kBvhJoints; ++j) {
      last[j] = euler_zxy_deg(frames[f].local[j].toRotationMatrix(), f ? &last[j] : nullptr);
      values.insert(values.end(), last[j].data(), last[j].data() + 3);
    }
  }
  return values;
}

BvhMotion hierarchy(const RestPose& rest, double scale) {
  using C = BvhChannel;
  BvhMotion m;
  for (int j = 0; j < kBvhJoints; ++j) {
    const JointSpec& s = kJoints[j];
    BvhJoint joint;
    joint.name = s.name;
    joint.parent = s.parent;
    joint.offset = rest.offset_m[j] * scale;
    joint.channels = {C::Zrotation, C::Xrotation, C::Yrotation};
    if (s.parent == kNone) joint.channels.insert(joint.channels.begin(), {C::Xposition, C::Yposition, C::Zposition});
    if (!s.end_site.isZero()) joint.end_site = rest.end_site_m[j] * scale;
    m.joints.push_back(std::move(joint));
  }
  return m;
}

// Hip and Thorax: the angle between each child bone as written and as in the input.
void measure_girdles(const std::vector<Pose>& poses, const RestPose& rest, const std::vector<Rotations>& world,
                     const std::vector<char>& degenerate, BvhSolveReport& report) {
  for (int g : {kBvhHip, kBvhThorax}) {
    std::vector<double> deg;
    for (size_t t = 0; t < poses.size(); ++t)
      if (!degenerate[t])
        for (int c : children()[static_cast<size_t>(g)])
          deg.push_back(angle_deg(world[t][g] * rest.offset_m[c], bone_vector(poses[t], kJoints[c].bone)));
    const double med = deg.empty() ? 0 : median(deg);
    const double max = deg.empty() ? 0 : *std::max_element(deg.begin(), deg.end());
    (g == kBvhHip ? report.hip_residual_median_deg : report.thorax_residual_median_deg) = med;
    (g == kBvhHip ? report.hip_residual_max_deg : report.thorax_residual_max_deg) = max;
  }
  report.degenerate_frames = std::count(degenerate.begin(), degenerate.end(), char{1});
}

}  // namespace

Eigen::Matrix3d bvh_axis_map(PositionFrame frame) {
  Matrix3d a;
  if (frame == PositionFrame::WorldZUp)
    a << 1, 0, 0, 0, 0, 1, 0, -1, 0;  // (x, y, z) -> (x, z, -y)
  else
    a << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // (x, y, z) -> (x, -y, -z)
  return a;
}

BvhMotion positions_to_bvh(const data::FloatArray& positions, PositionFrame frame, const BvhSolveOptions& options,
                           BvhSolveReport* report) {
  const double scale = units_per_metre(options);
  std::vector<Pose> poses = read_positions(positions, bvh_axis_map(frame));
  smooth_positions(poses, options.smooth);
  const RestPose rest = rest_pose(poses);

  std::vector<Rotations> world(poses.size());
  std::vector<char> degenerate(poses.size());
  for (size_t t = 0; t < poses.size(); ++t)
    degenerate[t] = !solve_frame(poses[t], rest, t ? &world[t - 1] : nullptr, world[t]);

  const std::vector<Keyframe> frames = interpolate(keyframes(poses, world), options.interp);
  BvhMotion motion = hierarchy(rest, scale);
  motion.frame_time_s = 1.0 / options.fps / static_cast<double>(options.interp + 1);
  motion.frames = static_cast<int64_t>(frames.size());
  motion.values = channel_values(frames, scale);
  if (report) {
    *report = BvhSolveReport{};
    measure_girdles(poses, rest, world, degenerate, *report);
  }
  return motion;
}

const std::vector<std::string>& bvh_joint_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const JointSpec& s : kJoints) n.emplace_back(s.name);
    return n;
  }();
  return names;
}

}  // namespace liftkit::motion
