// positions_to_bvh tests. Fixtures are walking-like Human3.6M sequences posed here by forward
// kinematics of a known skeleton; every check reads the motion back through the real FK (pose_at)
// and compares with the input after this file's own axis maps and units: a rigid pelvis and shoulder
// girdle is reproduced exactly, non-rigid girdles within the stated residuals; Y up from both input
// frames; units, smoothing (a known filter answer), interpolation (frame count, original frames, the
// half angle), unwrapping through 720 degrees, twist of straightening limbs, degenerate frames, refused
// inputs, write -> read.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <random>
#include <set>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "core/numbers.h"
#include "core/error.h"
#include "motion/bvh.h"
#include "motion/bvh_solve.h"
#include "tests/common/test_support.h"

namespace liftkit::motion {
namespace {

using Eigen::AngleAxisd;
using Eigen::Matrix3d;
using Eigen::Vector3d;

constexpr int kJ = 17;
const std::array<int, kJ> kParent = {-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15};
// The BVH joint at each Human3.6M joint (docs/bvh.md).
const std::array<int, kJ> kBvhOf = {0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 14, 15, 16, 18, 19};
// Bones by the Human3.6M joint they end at: out of a one-child joint, out of the Hip, out of the Thorax.
const std::vector<int> kSingleChildBones = {2, 3, 5, 6, 8, 10, 12, 13, 15, 16};
const std::vector<int> kHipBones = {1, 4, 7}, kThoraxBones = {9, 11, 14};
enum { kLShoulder = 11, kLElbow = 12, kLWrist = 13 };

// This file's own statement of docs/bvh.md's axis maps.
Matrix3d expected_axes(PositionFrame frame) {
  Matrix3d a;
  if (frame == PositionFrame::WorldZUp)
    a << 1, 0, 0, 0, 0, 1, 0, -1, 0;
  else
    a << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  return a;
}

Matrix3d rot(double deg, const Vector3d& axis) {
  return AngleAxisd(deg * kPi / 180, axis.normalized()).toRotationMatrix();
}
double angle_deg(const Vector3d& a, const Vector3d& b) { return std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / kPi; }
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}
double max_of(const std::vector<double>& v) { return v.empty() ? 0 : *std::max_element(v.begin(), v.end()); }

// ---------------------------------------------------------------- fixtures

using Joints = std::array<Vector3d, kJ>;

struct Walk {
  int64_t frames = 60;
  bool upright_pelvis = false;  // pelvis offsets exactly lateral / vertical (the root frame is the root's rotation)
  Vector3d spin_axis = Vector3d::Zero();  // world axis; non-zero: the root spins in place instead of walking
  double spin_deg_per_frame = 0;
  double knee_deg = 35, knee_swing_deg = 25;    // knee bend: knee_deg + knee_swing_deg * sin
  double elbow_deg = 30, elbow_swing_deg = 20;  // elbow bend, likewise
};
Walk walk_of(int64_t n) {
  Walk w;
  w.frames = n;
  return w;
}

// Rest offsets in Human3.6M world axes (Z up), the figure facing -Y with its left at +X, metres.
Joints rest_offsets(bool upright_pelvis) {
  Joints o;
  o[0] = Vector3d::Zero();
  o[1] = upright_pelvis ? Vector3d(-0.13, 0, 0) : Vector3d(-0.13, 0.01, -0.02);
  o[4] = upright_pelvis ? Vector3d(0.13, 0, 0) : Vector3d(0.13, 0.01, -0.02);
  o[7] = upright_pelvis ? Vector3d(0, 0, 0.23) : Vector3d(0, -0.02, 0.23);
  o[2] = o[5] = Vector3d(0, 0, -0.45);
  o[3] = o[6] = Vector3d(0, 0, -0.44);
  o[8] = Vector3d(0, 0.01, 0.25);
  o[9] = Vector3d(0, -0.07, 0.11);
  o[10] = Vector3d(0, 0.03, 0.115);
  o[11] = Vector3d(0.16, 0.02, -0.03);
  o[14] = Vector3d(-0.16, 0.02, -0.03);
  o[12] = o[15] = Vector3d(0, 0, -0.28);
  o[13] = o[16] = Vector3d(0, 0, -0.25);
  return o;
}

// One frame by FK: q[j] rotates joint j's children; rigid pelvis (q[0]) and girdle (q[8]).
Joints walk_pose(const Walk& w, int64_t t) {
  const Vector3d X = Vector3d::UnitX(), Y = Vector3d::UnitY(), Z = Vector3d::UnitZ();
  const double ph = 2 * kPi * static_cast<double>(t) / 50, s = std::sin(ph);
  std::array<Matrix3d, kJ> q;
  q.fill(Matrix3d::Identity());
  const bool spin = !w.spin_axis.isZero();
  q[0] = spin ? rot(w.spin_deg_per_frame * static_cast<double>(t), w.spin_axis)
              : rot(30 + 20 * std::sin(0.3 * ph), Z) * rot(5 * s, Y) * rot(4 * std::sin(2 * ph), X);
  for (const auto& [hip, knee, phase, side] : {std::array<double, 4>{1, 2, 0, -1}, {4, 5, kPi, 1}}) {
    const double a = ph + phase;
    q[static_cast<size_t>(hip)] =
        rot(-30 * std::sin(a), X) * rot(side * 5 * std::sin(a), Y) * rot(10 * std::sin(a + 1), Z);
    q[static_cast<size_t>(knee)] = rot(w.knee_deg + w.knee_swing_deg * std::sin(a + 0.5), X);  // 10 to 60 deg
  }
  q[7] = rot(5 * std::sin(2 * ph), X) * rot(8 * s, Z);
  q[8] = rot(-10 * s, Z) * rot(3, Y);
  q[9] = rot(10 * std::sin(ph / 2), X);
  for (const auto& [shoulder, elbow, phase, side] : {std::array<double, 4>{11, 12, 0, 1}, {14, 15, kPi, -1}}) {
    const double a = ph + phase;
    q[static_cast<size_t>(shoulder)] = rot(25 * std::sin(a), X) * rot(-side * 10, Y) * rot(side * 15 * std::sin(a), Z);
    q[static_cast<size_t>(elbow)] = rot(-(w.elbow_deg + w.elbow_swing_deg * std::sin(a)), X);  // 10 to 50 deg
  }
  const Joints off = rest_offsets(w.upright_pelvis);
  Joints p;
  std::array<Matrix3d, kJ> world;
  p[0] = spin ? Vector3d(0, 0, 1)
              : Vector3d(0.3 * std::sin(0.2 * ph), -1.2 * static_cast<double>(t) / 50, 0.92 + 0.02 * std::sin(2 * ph));
  world[0] = q[0];
  for (size_t j = 1; j < kJ; ++j) {
    const size_t parent = static_cast<size_t>(kParent[j]);
    p[j] = p[parent] + world[parent] * off[j];
    world[j] = world[parent] * q[j];
  }
  return p;
}

data::FloatArray to_array(const std::vector<Joints>& frames) {
  data::FloatArray a({static_cast<int64_t>(frames.size()), kJ, 3});
  for (size_t t = 0; t < frames.size(); ++t)
    for (size_t j = 0; j < kJ; ++j)
      for (size_t i = 0; i < 3; ++i) a.values[(t * kJ + j) * 3 + i] = static_cast<float>(frames[t][j][i]);
  return a;
}

std::vector<Joints> walk_frames(const Walk& w) {
  std::vector<Joints> f;
  for (int64_t t = 0; t < w.frames; ++t) f.push_back(walk_pose(w, t));
  return f;
}
data::FloatArray walk(const Walk& w = {}) { return to_array(walk_frames(w)); }

// A camera 8 m behind the walk looking along world +Y, tilted down 10 degrees: x right, y down, z forward.
data::FloatArray to_camera(const data::FloatArray& world) {
  Matrix3d r;
  r << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // rows: the camera axes in world coordinates
  r = rot(10, Vector3d::UnitX()) * r;
  const Vector3d centre(0.5, -8, 1.6);
  data::FloatArray cam = world;
  for (size_t i = 0; i < cam.values.size(); i += 3) {
    const Vector3d x(world.values[i], world.values[i + 1], world.values[i + 2]);
    const Vector3d c = r * (x - centre);
    for (size_t k = 0; k < 3; ++k) cam.values[i + k] = static_cast<float>(c[k]);
  }
  return cam;
}

// ---------------------------------------------------------------- reading a motion back

// The 17 Human3.6M joints as the file places them (FK), per frame, file units.
std::vector<Joints> fk_joints(const BvhMotion& m) {
  std::vector<Joints> out;
  for (int64_t f = 0; f < m.frames; ++f) {
    const BvhPose pose = pose_at(m, f);
    Joints j;
    for (size_t k = 0; k < kJ; ++k) j[k] = pose.position[static_cast<size_t>(kBvhOf[k])];
    out.push_back(j);
  }
  return out;
}

// The input in BVH axes and units.
std::vector<Joints> mapped(const data::FloatArray& x, const Matrix3d& axes, double scale) {
  std::vector<Joints> out(static_cast<size_t>(x.dim(0)));
  for (size_t t = 0; t < out.size(); ++t)
    for (size_t j = 0; j < kJ; ++j) {
      const float* v = x.data() + (t * kJ + j) * 3;
      out[t][j] = scale * (axes * Vector3d(v[0], v[1], v[2]));
    }
  return out;
}

Vector3d bone(const Joints& p, int c) {
  return p[static_cast<size_t>(c)] - p[static_cast<size_t>(kParent[static_cast<size_t>(c)])];
}

struct Fidelity {
  std::vector<double> single_deg, hip_deg, thorax_deg;
  double position_error = 0, root_error = 0;  // file units, max over frames
};

// Angles between the file's bones and the input's, over frames not in `skip`.
Fidelity fidelity(const BvhMotion& m, const data::FloatArray& x, const Matrix3d& axes, double scale,
                  const std::set<int64_t>& skip = {}) {
  const std::vector<Joints> got = fk_joints(m), want = mapped(x, axes, scale);
  EXPECT_EQ(got.size(), want.size());
  Fidelity f;
  for (size_t t = 0; t < std::min(got.size(), want.size()); ++t) {
    if (skip.count(static_cast<int64_t>(t))) continue;
    for (int c : kSingleChildBones) f.single_deg.push_back(angle_deg(bone(got[t], c), bone(want[t], c)));
    for (int c : kHipBones) f.hip_deg.push_back(angle_deg(bone(got[t], c), bone(want[t], c)));
    for (int c : kThoraxBones) f.thorax_deg.push_back(angle_deg(bone(got[t], c), bone(want[t], c)));
    for (size_t j = 0; j < kJ; ++j) f.position_error = std::max(f.position_error, (got[t][j] - want[t][j]).norm());
    f.root_error = std::max(f.root_error, (got[t][0] - want[t][0]).norm());
  }
  return f;
}

void print(const std::string& what, const BvhSolveReport& r) {
  fmt::print(
      "[ report   ] {}: Hip residual median {:.4f} max {:.4f} deg, Thorax residual median {:.4f} max {:.4f} deg, "
      "{} degenerate frames\n",
      what, r.hip_residual_median_deg, r.hip_residual_max_deg, r.thorax_residual_median_deg, r.thorax_residual_max_deg,
      r.degenerate_frames);
}
void print(const std::string& what, const Fidelity& f) {
  fmt::print(
      "[ fidelity ] {}: one-child bones median {:.2e} max {:.2e} deg; Hip bones median {:.4f} max {:.4f}; "
      "Thorax bones median {:.4f} max {:.4f}; positions max {:.2e}, root max {:.2e} (file units)\n",
      what, median(f.single_deg), max_of(f.single_deg), median(f.hip_deg), max_of(f.hip_deg), median(f.thorax_deg),
      max_of(f.thorax_deg), f.position_error, f.root_error);
}

double value(const BvhMotion& m, int64_t frame, size_t joint, size_t channel) {
  return m.values[static_cast<size_t>(frame * m.channel_count() + m.first_channel(joint)) + channel];
}

// ---------------------------------------------------------------- hierarchy

TEST(BvhSolve, HierarchyNamesChannelsAndEndSites) {
  const std::vector<std::string> names = {"Hip",       "RightHip",      "RightKnee",    "RightAnkle", "LeftHip",
                                          "LeftKnee",  "LeftAnkle",     "Spine",        "Chest",      "Thorax",
                                          "Neck",      "Head",          "LeftShoulder", "LeftUpArm",  "LeftElbow",
                                          "LeftWrist", "RightShoulder", "RightUpArm",   "RightElbow", "RightWrist"};
  EXPECT_EQ(bvh_joint_names(), names);
  const data::FloatArray x = walk(walk_of(20));
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {});
  ASSERT_EQ(m.joints.size(), names.size());
  const std::vector<int> parents = {-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 10, 9, 12, 13, 14, 9, 16, 17, 18};
  const std::set<std::string> ends = {"RightAnkle", "LeftAnkle", "Head", "LeftWrist", "RightWrist"};
  using C = BvhChannel;
  for (size_t j = 0; j < m.joints.size(); ++j) {
    EXPECT_EQ(m.joints[j].name, names[j]);
    EXPECT_EQ(m.joints[j].parent, parents[j]) << names[j];
    const std::vector<C> want =
        j == 0 ? std::vector<C>{C::Xposition, C::Yposition, C::Zposition, C::Zrotation, C::Xrotation, C::Yrotation}
               : std::vector<C>{C::Zrotation, C::Xrotation, C::Yrotation};
    EXPECT_EQ(m.joints[j].channels, want) << names[j];
    EXPECT_EQ(m.joints[j].end_site.has_value(), ends.count(names[j]) == 1) << names[j];
  }
  EXPECT_EQ(m.channel_count(), 63);
  EXPECT_TRUE(m.joints[0].offset.isZero());
  EXPECT_DOUBLE_EQ(m.frame_time_s, 0.02);
  // The inserted handles split their segment: Chest + Thorax = Spine -> Thorax, 25 cm; UpArm + Elbow = 28 cm.
  EXPECT_NEAR((m.joints[8].offset + m.joints[9].offset).norm(), 25.02, 1e-3);
  EXPECT_NEAR((m.joints[13].offset + m.joints[14].offset).norm(), 28.0, 1e-3);
  EXPECT_GT(m.joints[8].offset.norm(), 1.0);
  EXPECT_GT(m.joints[13].offset.norm(), 1.0);
  // The rest pose stands up: legs down, spine and neck up, left arm at +X.
  EXPECT_LT(m.joints[2].offset.y(), -44);
  EXPECT_GT(m.joints[7].offset.y(), 22);
  EXPECT_GT(m.joints[10].offset.y(), 5);
  EXPECT_GT(m.joints[14].offset.x(), 13);
  EXPECT_LT(m.joints[18].offset.x(), -13);
}

// ---------------------------------------------------------------- fidelity

TEST(BvhSolve, RigidGirdlesAreReproducedExactly) {
  const data::FloatArray x = walk(walk_of(100));
  BvhSolveReport report;
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {}, &report);
  print("rigid walk, WorldZUp", report);
  const Fidelity f = fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 100);
  print("rigid walk, WorldZUp", f);
  EXPECT_LT(max_of(f.single_deg), 1e-3);
  EXPECT_LT(max_of(f.hip_deg), 1e-3);
  EXPECT_LT(max_of(f.thorax_deg), 1e-3);
  EXPECT_LT(f.root_error, 1e-6);
  EXPECT_LT(f.position_error, 1e-3);  // cm: every joint, not only directions
  EXPECT_LT(report.hip_residual_max_deg, 1e-3);
  EXPECT_LT(report.thorax_residual_max_deg, 1e-3);
  EXPECT_EQ(report.degenerate_frames, 0);
}

TEST(BvhSolve, NonRigidGirdlesAreBestFits) {
  std::vector<Joints> frames = walk_frames(walk_of(200));
  std::mt19937 rng(7);
  std::normal_distribution<double> cm2(0, 0.02);
  for (Joints& p : frames)
    for (size_t j : {1, 4, 11, 14}) p[j] += Vector3d(cm2(rng), cm2(rng), cm2(rng));
  const data::FloatArray x = to_array(frames);
  BvhSolveReport report;
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {}, &report);
  print("walk, hips and shoulders jittered 2 cm", report);
  const Fidelity f = fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 100);
  print("walk, hips and shoulders jittered 2 cm", f);
  EXPECT_LT(median(f.single_deg), 1.0);
  EXPECT_LT(max_of(f.single_deg), 5.0);
  EXPECT_LT(f.root_error, 1e-6);
  EXPECT_EQ(report.degenerate_frames, 0);
  // The report measures what the file does, and the girdles really are non-rigid.
  EXPECT_NEAR(report.hip_residual_max_deg, max_of(f.hip_deg), 1e-6);
  EXPECT_NEAR(report.thorax_residual_max_deg, max_of(f.thorax_deg), 1e-6);
  EXPECT_NEAR(report.hip_residual_median_deg, median(f.hip_deg), 0.5);
  EXPECT_GT(report.hip_residual_median_deg, 0.5);
  EXPECT_GT(report.thorax_residual_median_deg, 0.5);

  // Best fit: turning the written Hip or Thorax by 0.5 deg about any axis moves its children's
  // positions further from the input's.
  const std::vector<Joints> got = fk_joints(m), want = mapped(x, expected_axes(PositionFrame::WorldZUp), 100);
  for (const auto& [centre, bones] : {std::pair{0, kHipBones}, std::pair{8, kThoraxBones}})
    for (size_t t = 0; t < got.size(); t += 20) {
      const auto error = [&](const Matrix3d& turn) {
        double e = 0;
        for (int c : bones) {
          const auto k = static_cast<size_t>(c);
          const auto o = static_cast<size_t>(centre);
          e += (turn * (got[t][k] - got[t][o]) - (want[t][k] - want[t][o])).squaredNorm();
        }
        return e;
      };
      for (int axis = 0; axis < 3; ++axis)
        for (double deg : {-0.5, 0.5})
          EXPECT_GT(error(rot(deg, Vector3d::Unit(axis))), error(Matrix3d::Identity()))
              << "frame " << t << " centre " << centre;
    }
}

TEST(BvhSolve, BothInputFramesGiveYUp) {
  const data::FloatArray world = walk(walk_of(50)), camera = to_camera(world);
  for (const auto& [frame, x, label] : {std::tuple{PositionFrame::WorldZUp, world, "WorldZUp"},
                                        std::tuple{PositionFrame::CameraYDown, camera, "CameraYDown"}}) {
    const Matrix3d a = bvh_axis_map(frame);
    EXPECT_TRUE(a.isApprox(expected_axes(frame), 1e-12)) << label;
    EXPECT_NEAR(a.determinant(), 1.0, 1e-12) << label;
    EXPECT_TRUE((a * a.transpose()).isIdentity(1e-12)) << label;

    const BvhMotion m = positions_to_bvh(x, frame, {});
    const Fidelity f = fidelity(m, x, expected_axes(frame), 100);
    print(label, f);
    EXPECT_LT(max_of(f.single_deg), 1e-3) << label;
    EXPECT_LT(f.position_error, 1e-3) << label;

    // The map from input to output, fitted from the data: a rotation, det +1 (no mirroring).
    const std::vector<Joints> got = fk_joints(m);
    Eigen::MatrixXd in(3, static_cast<Eigen::Index>(got.size() * (kJ - 1))), out(3, in.cols());
    Eigen::Index col = 0;
    for (size_t t = 0; t < got.size(); ++t) {
      const float* v = x.data() + t * kJ * 3;
      for (size_t j = 1; j < kJ; ++j, ++col) {
        in.col(col) = Vector3d(v[3 * j], v[3 * j + 1], v[3 * j + 2]) - Vector3d(v[0], v[1], v[2]);
        out.col(col) = (got[t][j] - got[t][0]) / 100;
      }
    }
    const Matrix3d fitted = out * in.transpose() * (in * in.transpose()).inverse();
    EXPECT_NEAR(fitted.determinant(), 1.0, 1e-4) << label;
    EXPECT_TRUE(fitted.isApprox(expected_axes(frame), 1e-4)) << label << "\n" << fitted;

    // Upright: the head is above both ankles in +Y on every frame.
    for (int64_t t = 0; t < m.frames; ++t) {
      const BvhPose p = pose_at(m, t);
      EXPECT_GT(p.position[11].y(), p.position[3].y() + 100) << label << " frame " << t;
      EXPECT_GT(p.position[11].y(), p.position[6].y() + 100) << label << " frame " << t;
    }
  }
}

// ---------------------------------------------------------------- options

TEST(BvhSolve, UnitsScaleOffsetsAndRootBy100) {
  const data::FloatArray x = walk(walk_of(30));
  BvhSolveOptions metres;
  metres.units = "m";
  const BvhMotion cm = positions_to_bvh(x, PositionFrame::WorldZUp, {}),
                  m = positions_to_bvh(x, PositionFrame::WorldZUp, metres);
  ASSERT_EQ(cm.values.size(), m.values.size());
  for (size_t j = 0; j < cm.joints.size(); ++j) {
    EXPECT_TRUE(cm.joints[j].offset.isApprox(100 * m.joints[j].offset, 1e-12) || cm.joints[j].offset.isZero()) << j;
    if (cm.joints[j].end_site) {
      EXPECT_TRUE(cm.joints[j].end_site->isApprox(100 * *m.joints[j].end_site, 1e-12)) << j;
    }
  }
  EXPECT_NEAR(cm.joints[2].offset.norm(), 45.0, 1e-4);
  EXPECT_NEAR(m.joints[2].offset.norm(), 0.45, 1e-6);
  for (int64_t t = 0; t < cm.frames; ++t)
    for (size_t c = 0; c < 63; ++c) {
      const double want = c < 3 ? 100 * value(m, t, 0, c) : value(m, t, 0, c);
      EXPECT_NEAR(value(cm, t, 0, c), want, 1e-9 * std::max(1.0, std::abs(want))) << "frame " << t << " channel " << c;
    }
  EXPECT_LT(fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 1).position_error, 1e-5);
}

// A still figure that jumps 1 m along world X at frame 5.
data::FloatArray step_sequence() {
  std::vector<Joints> frames(12, walk_pose({}, 0));
  for (size_t t = 5; t < frames.size(); ++t)
    for (Vector3d& p : frames[t]) p.x() += 1.0;
  return to_array(frames);
}

TEST(BvhSolve, SmoothingIsTheFirstOrderFilter) {
  const data::FloatArray x = step_sequence();
  const double x0_cm = 100 * static_cast<double>(x.values[0]);
  const BvhMotion raw = positions_to_bvh(x, PositionFrame::WorldZUp, {});
  for (int64_t t = 0; t < raw.frames; ++t) EXPECT_NEAR(value(raw, t, 0, 0), x0_cm + (t >= 5 ? 100 : 0), 1e-4) << t;
  for (double a : {0.5, 0.9}) {
    BvhSolveOptions o;
    o.smooth = a;
    const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, o);
    for (int64_t t = 0; t < m.frames; ++t) {
      const double want =
          x0_cm + (t >= 5 ? 100 * (1 - std::pow(a, static_cast<double>(t - 4))) : 0);  // 50, 75, 87.5, ...
      EXPECT_NEAR(value(m, t, 0, 0), want, 1e-4) << "a " << a << " frame " << t;
      // The whole figure moves together, so its rotations do not change.
      for (size_t c = 3; c < 63; ++c)
        EXPECT_NEAR(value(m, t, 0, c), value(raw, 0, 0, c), 1e-4) << a << " " << t << " " << c;
    }
  }
}

TEST(BvhSolve, InterpolationKeepsOriginalFramesAndSlerps) {
  const data::FloatArray x = walk(walk_of(20));
  const BvhMotion base = positions_to_bvh(x, PositionFrame::WorldZUp, {});
  BvhSolveOptions o;
  o.interp = 3;
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, o);
  EXPECT_EQ(m.frames, 19 * 4 + 1);
  EXPECT_DOUBLE_EQ(m.frame_time_s, 0.02 / 4);
  const std::vector<Joints> a = fk_joints(base), b = fk_joints(m);
  double worst = 0;
  for (size_t t = 0; t < a.size(); ++t)
    for (size_t j = 0; j < kJ; ++j) worst = std::max(worst, (a[t][j] - b[4 * t][j]).norm());
  EXPECT_LT(worst, 1e-6);  // cm; the last frame included

  // Two frames: the left elbow bends 20 -> 80 deg about its hinge, the root turns 90 deg about the
  // vertical and moves 10 cm. One frame between: the elbow at 50, the root at 45 deg and 5 cm.
  Walk upright;
  upright.upright_pelvis = true;
  std::vector<Joints> two(2, walk_pose(upright, 0));
  const auto bend = [](Joints& p, double deg, double turn_deg, double shift_m) {
    const Vector3d upper = p[kLElbow] - p[kLShoulder];
    const Vector3d axis = upper.cross(Vector3d(0, -1, 0)).normalized();  // forearm bends forward (-Y)
    p[kLWrist] = p[kLElbow] + 0.25 * (rot(deg, axis) * upper.normalized());
    const Vector3d hip = p[0];
    for (Vector3d& q : p) q = hip + Vector3d(shift_m, 0, 0) + rot(turn_deg, Vector3d::UnitZ()) * (q - hip);
  };
  bend(two[0], 20, 0, 0);
  bend(two[1], 80, 90, 0.1);
  o.interp = 1;
  const BvhMotion mid = positions_to_bvh(to_array(two), PositionFrame::WorldZUp, o);
  ASSERT_EQ(mid.frames, 3);
  const std::vector<Joints> p = fk_joints(mid);
  EXPECT_NEAR(angle_deg(bone(p[1], kLElbow), bone(p[1], kLWrist)), 50, 1e-3);
  EXPECT_NEAR(angle_deg(bone(p[0], kLElbow), bone(p[0], kLWrist)), 20, 1e-3);
  EXPECT_NEAR(angle_deg(bone(p[2], kLElbow), bone(p[2], kLWrist)), 80, 1e-3);
  EXPECT_NEAR(value(mid, 1, 0, 0), 0.5 * (value(mid, 0, 0, 0) + value(mid, 2, 0, 0)), 1e-9);
  EXPECT_NEAR(value(mid, 2, 0, 0) - value(mid, 0, 0, 0), 10, 1e-4);
  const Vector3d left0 = pose_at(mid, 0).rotation[0].col(0), left1 = pose_at(mid, 1).rotation[0].col(0);
  EXPECT_NEAR(angle_deg(left0, left1), 45, 1e-4);
}

TEST(BvhSolve, SpinningThrough720DegreesIsUnwrapped) {
  // The root turns 6 deg per frame for 120 frames about each of the BVH axes (world X, Z, -Y), through
  // gimbal lock (x = 90, frame 15) in the X spin.
  const std::array<std::pair<Vector3d, size_t>, 3> spins = {
      {{Vector3d::UnitX(), 4}, {Vector3d::UnitZ(), 5}, {-Vector3d::UnitY(), 3}}};
  for (const auto& [axis, channel] : spins) {
    Walk w = walk_of(121);
    w.upright_pelvis = true;
    w.spin_axis = axis;
    w.spin_deg_per_frame = 6;
    const data::FloatArray x = walk(w);
    BvhSolveReport report;
    const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {}, &report);
    double worst = 0;
    for (int64_t t = 1; t < m.frames; ++t)
      for (size_t c = 3; c < 63; ++c) worst = std::max(worst, std::abs(value(m, t, 0, c) - value(m, t - 1, 0, c)));
    EXPECT_LT(worst, 20) << "largest step between frames, deg; axis " << axis.transpose();
    EXPECT_NEAR(std::abs(value(m, 120, 0, channel) - value(m, 0, 0, channel)), 720, 1e-6) << axis.transpose();
    EXPECT_EQ(report.degenerate_frames, 0);
    EXPECT_LT(fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 100).position_error, 1e-3);
  }
}

// The largest rotation of any joint between two frames of the file, degrees.
double largest_step_deg(const BvhMotion& m) {
  double worst = 0;
  for (int64_t t = 1; t < m.frames; ++t) {
    const BvhPose a = pose_at(m, t - 1), b = pose_at(m, t);
    for (size_t j = 0; j < a.rotation.size(); ++j)
      worst = std::max(worst, AngleAxisd(a.rotation[j].transpose() * b.rotation[j]).angle() * 180 / kPi);
  }
  return worst;
}

TEST(BvhSolve, LimbsThatStraightenKeepTheirTwist) {
  // Knees and elbows bend 1 +- 2 deg: through straight into hyperextension twice a cycle. The
  // hinge axis keeps its sign, so no joint turns by more than the motion itself (about 6 deg).
  Walk w = walk_of(100);
  w.knee_deg = w.elbow_deg = 1;
  w.knee_swing_deg = w.elbow_swing_deg = 2;
  const data::FloatArray x = walk(w);
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {});
  const double bent = largest_step_deg(positions_to_bvh(walk(walk_of(100)), PositionFrame::WorldZUp, {}));
  const double straightening = largest_step_deg(m);
  fmt::print("[ twist    ] largest per-frame joint rotation: {:.2f} deg bent, {:.2f} deg straightening\n", bent,
             straightening);
  EXPECT_LT(straightening, 15);
  EXPECT_LT(max_of(fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 100).single_deg), 1e-3);

  // The same with 5 mm of noise on every joint, smoothed with a = 0.8: the hinge plane of a nearly
  // straight limb is noise, and the last frame's axis holds the twist (90 deg steps without it).
  std::vector<Joints> frames = walk_frames(w);
  std::mt19937 rng(3);
  std::normal_distribution<double> mm5(0, 0.005);
  for (Joints& p : frames)
    for (Vector3d& v : p) v += Vector3d(mm5(rng), mm5(rng), mm5(rng));
  BvhSolveOptions o;
  o.smooth = 0.8;
  const BvhMotion noisy = positions_to_bvh(to_array(frames), PositionFrame::WorldZUp, o);
  const double noisy_step = largest_step_deg(noisy);
  fmt::print("[ twist    ] noisy, smoothed, nearly straight limbs: {:.2f} deg\n", noisy_step);
  EXPECT_LT(noisy_step, 30);
}

// ---------------------------------------------------------------- degenerate and bad inputs

TEST(BvhSolve, DegenerateFramesAreFiniteAndCounted) {
  std::vector<Joints> frames = walk_frames(walk_of(10));
  Joints& straight = frames[3];
  straight[kLWrist] = straight[kLElbow] + (straight[kLElbow] - straight[kLShoulder]) * (0.25 / 0.28);
  frames[7][kLElbow] = frames[7][kLShoulder];  // coincident joints
  const data::FloatArray x = to_array(frames);
  BvhSolveReport report;
  const BvhMotion m = positions_to_bvh(x, PositionFrame::WorldZUp, {}, &report);
  print("straight arm at frame 3, coincident joints at frame 7", report);
  EXPECT_EQ(report.degenerate_frames, 2);
  for (double v : m.values) ASSERT_TRUE(std::isfinite(v));
  const Fidelity f = fidelity(m, x, expected_axes(PositionFrame::WorldZUp), 100, {7});
  EXPECT_LT(max_of(f.single_deg), 1e-3);  // the straight arm keeps its direction; only its twist is guessed
  EXPECT_LT(report.hip_residual_max_deg, 1e-3);

  // Every joint at one point on every frame: nothing is defined, still nothing is NaN.
  std::vector<Joints> same(3);
  for (Joints& p : same) p.fill(Vector3d(0.1, 0.2, 0.3));
  const BvhMotion collapsed = positions_to_bvh(to_array(same), PositionFrame::CameraYDown, {}, &report);
  EXPECT_EQ(report.degenerate_frames, 3);
  for (double v : collapsed.values) ASSERT_TRUE(std::isfinite(v));
  for (const BvhJoint& j : collapsed.joints) ASSERT_TRUE(j.offset.allFinite());
}

template <class E>
void expect_throw(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one mentioning " << needle;
  } catch (const E& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
}

TEST(BvhSolve, BadInputsThrowWithClearMessages) {
  const auto solve = [](const data::FloatArray& x, const BvhSolveOptions& o = {}) {
    return [x, o] { positions_to_bvh(x, PositionFrame::WorldZUp, o); };
  };
  const data::FloatArray good = walk(walk_of(5));
  expect_throw<Error>(solve(data::FloatArray({5, 16, 3})), "expected [T, 17, 3]");
  expect_throw<Error>(solve(data::FloatArray({5, 17, 2})), "found [5, 17, 2]");
  expect_throw<Error>(solve(data::FloatArray({17, 3})), "expected [T, 17, 3]");
  expect_throw<Error>(solve(data::FloatArray({0, 17, 3})), "found [0, 17, 3]");
  data::FloatArray nan = good;
  nan.values[(2 * kJ + 13) * 3 + 1] = std::nanf("");
  expect_throw<Error>(solve(nan), "frame 2 joint 13: expected finite");
  const auto with = [](auto set) {
    BvhSolveOptions o;
    set(o);
    return o;
  };
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.smooth = 1.0; })),
                           "smooth (--smooth): expected 0 <= a < 1, found 1");
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.smooth = -0.1; })), "found -0.1");
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.smooth = std::nan(""); })), "smooth");
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.interp = -1; })),
                           "interp (--interp): expected 0 to 1000 frames, found -1");
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.units = "mm"; })),
                           "units: expected \"cm\" or \"m\", found \"mm\"");
  expect_throw<UsageError>(solve(good, with([](auto& o) { o.fps = 0; })), "fps: expected a number > 0, found 0");
  EXPECT_NO_THROW(positions_to_bvh(walk(walk_of(1)), PositionFrame::WorldZUp, with([](auto& o) { o.interp = 2; })));
}

// ---------------------------------------------------------------- the file

TEST(BvhSolve, WriteParseRoundTrip) {
  const data::FloatArray x = walk(walk_of(25));
  BvhSolveOptions o;
  o.fps = 25;
  const BvhMotion m = positions_to_bvh(x, PositionFrame::CameraYDown, o);
  const liftkit::testing::ScopedTempDir dir("bvh_solve");
  const std::string path = dir.file("round_trip.bvh");
  write_bvh(m, path);
  const BvhMotion r = read_bvh(path);
  EXPECT_EQ(format_bvh(parse_bvh(format_bvh(m), "text")), format_bvh(r));
  ASSERT_EQ(r.joints.size(), m.joints.size());
  for (size_t j = 0; j < m.joints.size(); ++j) {
    EXPECT_EQ(r.joints[j].name, m.joints[j].name);
    EXPECT_EQ(r.joints[j].parent, m.joints[j].parent);
    EXPECT_EQ(r.joints[j].channels, m.joints[j].channels);
    EXPECT_LT((r.joints[j].offset - m.joints[j].offset).cwiseAbs().maxCoeff(), 5e-7);
    EXPECT_EQ(r.joints[j].end_site.has_value(), m.joints[j].end_site.has_value());
  }
  EXPECT_DOUBLE_EQ(r.frame_time_s, 0.04);
  ASSERT_EQ(r.frames, m.frames);
  ASSERT_EQ(r.values.size(), m.values.size());
  for (size_t i = 0; i < m.values.size(); ++i) ASSERT_NEAR(r.values[i], m.values[i], 5e-7) << i;
  const Fidelity f = fidelity(r, x, expected_axes(PositionFrame::CameraYDown), 100);
  EXPECT_LT(f.root_error, 1e-6);
  EXPECT_LT(max_of(f.single_deg), 1e-3);
  EXPECT_LT(f.position_error, 1e-3);
}

}  // namespace
}  // namespace liftkit::motion
