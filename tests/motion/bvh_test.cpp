// BVH tests: forward kinematics against explicitly multiplied rotations (known answers), the
// writer's exact text, write -> read round trips of random hierarchies, CRLF/tab/wrapping
// variants, a CMU-style 31-joint file, and every malformed input refused at the right line.
#include "motion/bvh.h"

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "core/numbers.h"
#include "core/error.h"
#include "tests/common/test_support.h"

namespace liftkit::motion {
namespace {

namespace fs = std::filesystem;
using C = BvhChannel;
using Eigen::Vector3d;

constexpr double kDeg = kDegToRad;

Eigen::Matrix3d rot(double degrees, const Vector3d& axis) {
  return Eigen::AngleAxisd(degrees * kDeg, axis).toRotationMatrix();
}

BvhJoint joint(const std::string& name, int parent, Vector3d offset, std::vector<BvhChannel> channels = {},
               std::optional<Vector3d> end_site = std::nullopt) {
  BvhJoint j;
  j.name = name;
  j.parent = parent;
  j.offset = offset;
  j.channels = std::move(channels);
  j.end_site = end_site;
  return j;
}

BvhMotion motion(std::vector<BvhJoint> joints, int64_t frames, std::vector<double> values) {
  BvhMotion m;
  m.joints = std::move(joints);
  m.frames = frames;
  m.values = std::move(values);
  return m;
}

// The message of the liftkit::Error that `f` throws, or a test failure.
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no liftkit::Error thrown";
  return "";
}

std::string parse_error(const std::string& text) {
  return error_of([&] { parse_bvh(text, "t.bvh"); });
}

void expect_near(const Vector3d& a, const Vector3d& b, double tol) {
  EXPECT_LT((a - b).norm(), tol) << "got (" << a.transpose() << "), want (" << b.transpose() << ")";
}

// Field-by-field equality; exact, since both sides parse the same numbers.
void expect_same(const BvhMotion& a, const BvhMotion& b) {
  ASSERT_EQ(a.joints.size(), b.joints.size());
  for (size_t j = 0; j < a.joints.size(); ++j) {
    SCOPED_TRACE(a.joints[j].name);
    EXPECT_EQ(a.joints[j].name, b.joints[j].name);
    EXPECT_EQ(a.joints[j].parent, b.joints[j].parent);
    EXPECT_EQ(a.joints[j].offset, b.joints[j].offset);
    EXPECT_EQ(a.joints[j].channels, b.joints[j].channels);
    EXPECT_EQ(a.joints[j].end_site, b.joints[j].end_site);
  }
  EXPECT_EQ(a.frames, b.frames);
  EXPECT_EQ(a.frame_time_s, b.frame_time_s);
  EXPECT_EQ(a.values, b.values);
}

// ---------------------------------------------------------------- forward kinematics

TEST(BvhKinematics, Zrotation90MapsXOffsetToY) {
  const BvhMotion m = parse_bvh(
      "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 1 Zrotation\n"
      " JOINT b\n {\n  OFFSET 1 0 0\n  CHANNELS 0\n }\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.04\n90\n",
      "chain");
  const BvhPose pose = pose_at(m, 0);
  expect_near(pose.position[0], Vector3d::Zero(), 1e-12);
  expect_near(pose.position[1], Vector3d(0, 1, 0), 1e-12);
}

TEST(BvhKinematics, RotationChannelsComposeIntrinsicallyInFileOrder) {
  const Vector3d offset(0.3, -1.2, 2.0);
  const Eigen::Matrix3d zxy =
      rot(30, Vector3d::UnitZ()) * rot(50, Vector3d::UnitX()) * rot(-70, Vector3d::UnitY());
  const Eigen::Matrix3d yxz =
      rot(-70, Vector3d::UnitY()) * rot(50, Vector3d::UnitX()) * rot(30, Vector3d::UnitZ());
  ASSERT_GT((zxy * offset - yxz * offset).norm(), 0.5);  // the angles do not commute: the test can fail

  const BvhMotion zxy_motion = motion(
      {joint("a", -1, Vector3d::Zero(), {C::Zrotation, C::Xrotation, C::Yrotation}), joint("b", 0, offset)},
      1, {30, 50, -70});
  const BvhPose pose = pose_at(zxy_motion, 0);
  EXPECT_TRUE(pose.rotation[0].isApprox(zxy, 1e-12));
  EXPECT_TRUE(pose.rotation[1].isApprox(zxy, 1e-12));  // a joint without channels inherits its parent's
  expect_near(pose.position[1], zxy * offset, 1e-12);

  const BvhMotion yxz_motion = motion(
      {joint("a", -1, Vector3d::Zero(), {C::Yrotation, C::Xrotation, C::Zrotation}), joint("b", 0, offset)},
      1, {-70, 50, 30});
  expect_near(pose_at(yxz_motion, 0).position[1], yxz * offset, 1e-12);
}

TEST(BvhKinematics, RootTranslationChannelsAddToItsOffsetPerFrame) {
  const BvhMotion m =
      motion({joint("root", -1, Vector3d(1, 2, 3),
                    {C::Xposition, C::Yposition, C::Zposition, C::Zrotation, C::Yrotation, C::Xrotation}),
              joint("child", 0, Vector3d(1, 0, 0))},
             2, {0, 0, 0, 0, 0, 0, /*frame 1:*/ 10, 20, 30, 90, 0, 0});
  const BvhPose rest = pose_at(m, 0);
  expect_near(rest.position[0], Vector3d(1, 2, 3), 1e-12);
  expect_near(rest.position[1], Vector3d(2, 2, 3), 1e-12);
  const BvhPose moved = pose_at(m, 1);
  expect_near(moved.position[0], Vector3d(11, 22, 33), 1e-12);
  expect_near(moved.position[1], Vector3d(11, 23, 33), 1e-12);
}

TEST(BvhKinematics, NonRootPositionChannelsMoveInTheParentFrame) {
  // The child's t = (0, 3, 2) joins its offset (1, 0, 0) in the root's frame (not its own),
  // rotated by Rz(90): (-3, 1, 2). The grandchild's offset (0, 1, 0) turns by Rz(90) Rx(90)
  // into (0, 0, 1).
  const BvhMotion m =
      motion({joint("root", -1, Vector3d::Zero(), {C::Zrotation}),
              joint("child", 0, Vector3d(1, 0, 0), {C::Xposition, C::Yposition, C::Zposition, C::Xrotation}),
              joint("grandchild", 1, Vector3d(0, 1, 0))},
             1, {90, 0, 3, 2, 90});
  const BvhPose pose = pose_at(m, 0);
  expect_near(pose.position[1], Vector3d(-3, 1, 2), 1e-12);
  expect_near(pose.position[2], Vector3d(-3, 1, 3), 1e-12);
}

TEST(BvhKinematics, SeveralRootsAreIndependent) {
  const BvhMotion m = parse_bvh(
      "HIERARCHY\nROOT a\n{\nOFFSET 1 0 0\nCHANNELS 1 Zrotation\nJOINT a1\n{\nOFFSET 1 0 0\n}\n}\n"
      "ROOT b\n{\nOFFSET 0 0 5\nCHANNELS 1 Xposition\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.1\n90 7\n",
      "two roots");
  ASSERT_EQ(m.joints.size(), 3u);
  EXPECT_EQ(m.joints[2].parent, -1);
  const BvhPose pose = pose_at(m, 0);
  expect_near(pose.position[1], Vector3d(1, 1, 0), 1e-12);
  expect_near(pose.position[2], Vector3d(7, 0, 5), 1e-12);
  EXPECT_TRUE(pose.rotation[2].isIdentity(0));
  expect_same(parse_bvh(format_bvh(m), "again"), m);
}

TEST(BvhKinematics, FrameOutsideTheMotionIsAnInternalError) {
  const BvhMotion m = motion({joint("a", -1, Vector3d::Zero(), {C::Zrotation})}, 2, {1, 2});
  EXPECT_THROW(pose_at(m, 2), InternalError);
  EXPECT_THROW(pose_at(m, -1), InternalError);
  BvhMotion short_values = m;
  short_values.values.pop_back();
  EXPECT_THROW(pose_at(short_values, 0), InternalError);
}

// ---------------------------------------------------------------- writer

BvhMotion small_motion() {
  BvhMotion m = motion(
      {joint("Hips", -1, Vector3d(1, 2.5, -3),
             {C::Xposition, C::Yposition, C::Zposition, C::Zrotation, C::Xrotation, C::Yrotation}),
       joint("Chest", 0, Vector3d(0, 10, 0), {C::Zrotation, C::Xrotation, C::Yrotation}, Vector3d(0, 5, 0)),
       joint("LeftLeg", 0, Vector3d(2, -1, 0), {}, Vector3d(0, -40, 0))},
      2, {0.1, 0.2, 0.3, 90, -45.5, 1e-7, 1, 2, 3, -1.25, 0, 0, 0, 0, 0, 1, 2, 1234.5678901});
  m.frame_time_s = 1.0 / 30;
  return m;
}

TEST(BvhWriter, KnownText) {
  EXPECT_EQ(format_bvh(small_motion()),
            "HIERARCHY\n"
            "ROOT Hips\n"
            "{\n"
            "\tOFFSET 1.000000 2.500000 -3.000000\n"
            "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            "\tJOINT Chest\n"
            "\t{\n"
            "\t\tOFFSET 0.000000 10.000000 0.000000\n"
            "\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"
            "\t\tEnd Site\n"
            "\t\t{\n"
            "\t\t\tOFFSET 0.000000 5.000000 0.000000\n"
            "\t\t}\n"
            "\t}\n"
            "\tJOINT LeftLeg\n"
            "\t{\n"
            "\t\tOFFSET 2.000000 -1.000000 0.000000\n"
            "\t\tCHANNELS 0\n"
            "\t\tEnd Site\n"
            "\t\t{\n"
            "\t\t\tOFFSET 0.000000 -40.000000 0.000000\n"
            "\t\t}\n"
            "\t}\n"
            "}\n"
            "MOTION\n"
            "Frames: 2\n"
            "Frame Time: 0.033333333\n"
            "0.100000 0.200000 0.300000 90.000000 -45.500000 0.000000 1.000000 2.000000 3.000000\n"
            "-1.250000 0.000000 0.000000 0.000000 0.000000 0.000000 1.000000 2.000000 1234.567890\n");
}

TEST(BvhWriter, FrameTimeKeepsSixDecimalsAndNoMore) {
  BvhMotion m = small_motion();
  m.frame_time_s = 0.02;
  EXPECT_NE(format_bvh(m).find("\nFrame Time: 0.020000\n"), std::string::npos);
  m.frame_time_s = 1.0 / 120;
  EXPECT_NE(format_bvh(m).find("\nFrame Time: 0.008333333\n"), std::string::npos);
}

TEST(BvhWriter, RefusesInconsistentMotions) {
  const std::vector<std::pair<std::function<void(BvhMotion&)>, std::string>> cases = {
      {[](BvhMotion& m) { m.joints.clear(); }, "expected at least one joint"},
      {[](BvhMotion& m) { m.values.pop_back(); }, "expected frames x channels values (2 x 9), found 17"},
      {[](BvhMotion& m) { m.frames = -1; }, "expected frames x channels values (-1 x 9)"},
      {[](BvhMotion& m) { m.values[4] = std::nan(""); }, "expected finite values, found nan at index 4"},
      {[](BvhMotion& m) { m.frame_time_s = 0; }, "expected a frame time of at least 1e-6 s"},
      {[](BvhMotion& m) { m.frame_time_s = INFINITY; }, "expected a frame time of at least 1e-6 s"},
      {[](BvhMotion& m) { m.joints[1].name = ""; },
       "joint 1 '': expected a name without whitespace or braces"},
      {[](BvhMotion& m) { m.joints[1].name = "Left Leg"; },
       "joint 1 'Left Leg': expected a name without whitespace"},
      {[](BvhMotion& m) { m.joints[1].name = "a{b"; }, "expected a name without whitespace or braces"},
      {[](BvhMotion& m) { m.joints[2].name = "Hips"; }, "joint 2 'Hips': expected a unique name"},
      {[](BvhMotion& m) { m.joints[1].parent = 2; },
       "joint 1 'Chest': expected a parent from -1 to 0 (parents precede children), found 2"},
      {[](BvhMotion& m) { m.joints[2].parent = -2; }, "joint 2 'LeftLeg': expected a parent from -1 to 1"},
      {[](BvhMotion& m) { m.joints[1].channels[2] = C::Zrotation; },
       "joint 1 'Chest': expected each channel once"},
      {[](BvhMotion& m) { m.joints[1].offset.x() = INFINITY; }, "joint 1 'Chest': expected finite offsets"},
      {[](BvhMotion& m) { m.joints[2].end_site->y() = std::nan(""); },
       "joint 2 'LeftLeg': expected finite offsets"},
      {[](BvhMotion& m) { m.joints.push_back(joint("Neck", 1, Vector3d(0, 1, 0))); },
       "joint 3 'Neck': expected depth-first order (it follows a joint outside the subtree of its parent "
       "'Chest')"},
  };
  for (const auto& [mutate, needle] : cases) {
    SCOPED_TRACE(needle);
    BvhMotion m = small_motion();
    mutate(m);
    const std::string message = error_of([&] { format_bvh(m); });
    EXPECT_EQ(message.rfind("BVH motion: ", 0), 0u) << message;
    EXPECT_NE(message.find(needle), std::string::npos) << message;
  }
}

// ---------------------------------------------------------------- round trips

// Random depth-first hierarchies: random channel subsets in random orders (position channels on
// any joint), several roots now and then, End Sites on most leaves and some inner joints.
BvhMotion random_motion(std::mt19937& rng, int joints, int64_t frames) {
  std::uniform_real_distribution<double> length(-50, 50), angle(-180, 180), unit(0, 1);
  BvhMotion m;
  std::vector<int> path;  // the last joint and its ancestors
  std::vector<bool> has_child(static_cast<size_t>(joints), false);
  for (int j = 0; j < joints; ++j) {
    int parent = -1;
    if (j > 0 && unit(rng) > 0.1) {
      const size_t depth = std::uniform_int_distribution<size_t>(0, path.size() - 1)(rng);
      parent = path[depth];
      path.resize(depth + 1);
      has_child[static_cast<size_t>(parent)] = true;
    } else {
      path.clear();
    }
    path.push_back(j);
    std::vector<BvhChannel> channels = {C::Xposition, C::Yposition, C::Zposition,
                                        C::Xrotation, C::Yrotation, C::Zrotation};
    std::shuffle(channels.begin(), channels.end(), rng);
    channels.resize(parent < 0 ? 6 : std::uniform_int_distribution<size_t>(0, 6)(rng));
    m.joints.push_back(joint(fmt::format("j{}_{}", j, parent), parent,
                             Vector3d(length(rng), length(rng), length(rng)), channels));
  }
  for (size_t j = 0; j < m.joints.size(); ++j)
    if (unit(rng) < (has_child[j] ? 0.2 : 0.8))
      m.joints[j].end_site = Vector3d(length(rng), length(rng), length(rng));
  m.frames = frames;
  m.frame_time_s = unit(rng) < 0.5 ? 1.0 / 30 : 1.0 / 120;
  for (int64_t f = 0; f < frames; ++f)
    for (const BvhJoint& jt : m.joints)
      for (BvhChannel c : jt.channels) m.values.push_back(c <= C::Zposition ? length(rng) : angle(rng));
  return m;
}

TEST(BvhRoundTrip, RandomMotionsKeepStructureValuesAndPositions) {
  std::mt19937 rng(20261215);
  for (int trial = 0; trial < 25; ++trial) {
    SCOPED_TRACE(trial);
    const BvhMotion m = random_motion(rng, 2 + trial % 12, 1 + trial % 5);
    const std::string text = format_bvh(m);
    const BvhMotion back = parse_bvh(text, "random");
    ASSERT_EQ(back.joints.size(), m.joints.size());
    for (size_t j = 0; j < m.joints.size(); ++j) {
      EXPECT_EQ(back.joints[j].name, m.joints[j].name);
      EXPECT_EQ(back.joints[j].parent, m.joints[j].parent);
      EXPECT_EQ(back.joints[j].channels, m.joints[j].channels);
      expect_near(back.joints[j].offset, m.joints[j].offset, 1e-6);
      ASSERT_EQ(back.joints[j].end_site.has_value(), m.joints[j].end_site.has_value());
      if (m.joints[j].end_site) expect_near(*back.joints[j].end_site, *m.joints[j].end_site, 1e-6);
    }
    ASSERT_EQ(back.frames, m.frames);
    EXPECT_NEAR(back.frame_time_s, m.frame_time_s, 1e-9);
    ASSERT_EQ(back.values.size(), m.values.size());
    for (size_t i = 0; i < m.values.size(); ++i) EXPECT_NEAR(back.values[i], m.values[i], 1e-6);
    for (int64_t f = 0; f < m.frames; ++f) {
      const BvhPose want = pose_at(m, f), got = pose_at(back, f);
      for (size_t j = 0; j < m.joints.size(); ++j) expect_near(got.position[j], want.position[j], 1e-4);
    }
    EXPECT_EQ(format_bvh(back), text);  // the written text is a fixed point
  }
}

TEST(BvhRoundTrip, WriteThenReadAFile) {
  const liftkit::testing::ScopedTempDir tmp("bvh");
  const fs::path dir = tmp.path();
  const std::string path = (dir / "walk.bvh").string();
  const BvhMotion m = small_motion();
  write_bvh(m, path);
  expect_same(read_bvh(path), parse_bvh(format_bvh(m), "text"));

  BvhMotion bad = m;
  bad.values.pop_back();
  EXPECT_EQ(
      error_of([&] { write_bvh(bad, path); }).rfind(path + ": BVH motion: expected frames x channels", 0),
      0u);
  const std::string missing = (dir / "missing.bvh").string();
  EXPECT_EQ(error_of([&] { read_bvh(missing); }), missing + ": no such file; expected a BVH file");
  EXPECT_EQ(error_of([&] { read_bvh(dir.string()); }),
            dir.string() + ": is a directory, not a regular file; expected a BVH file");
  std::ofstream(dir / "broken.bvh") << "HIERARCHY\nROOT a\n{\nOFFSET 0 0\n}\n";
  EXPECT_EQ(
      error_of([&] { read_bvh((dir / "broken.bvh").string()); }),
      (dir / "broken.bvh").string() + ":5: expected OFFSET z of joint 'a' (a finite number), found '}'");
}

// ---------------------------------------------------------------- layout variants

// The file most malformed cases below edit, one line each (tabs, LF).
const std::vector<std::string> kBase = {
    "HIERARCHY",                                                                 // 1
    "ROOT Hips",                                                                 // 2
    "{",                                                                         // 3
    "\tOFFSET 0 0 0",                                                            // 4
    "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",  // 5
    "\tJOINT Chest",                                                             // 6
    "\t{",                                                                       // 7
    "\t\tOFFSET 0 10 0",                                                         // 8
    "\t\tCHANNELS 3 Zrotation Xrotation Yrotation",                              // 9
    "\t\tEnd Site",                                                              // 10
    "\t\t{",                                                                     // 11
    "\t\t\tOFFSET 0 5 0",                                                        // 12
    "\t\t}",                                                                     // 13
    "\t}",                                                                       // 14
    "}",                                                                         // 15
    "MOTION",                                                                    // 16
    "Frames: 2",                                                                 // 17
    "Frame Time: 0.033333",                                                      // 18
    "1 2 3 10 20 30 40 50 60",                                                   // 19
    "4 5 6 -10 -20 -30 -40 -50 -60",                                             // 20
};

std::string join(const std::vector<std::string>& lines, const std::string& eol = "\n") {
  std::string text;
  for (const std::string& line : lines) text += line + eol;
  return text;
}

// kBase with some 1-based lines replaced ("" keeps the numbering) and only the first `keep`.
std::string base_with(const std::map<size_t, std::string>& lines, size_t keep = kBase.size()) {
  std::vector<std::string> edited(kBase.begin(), kBase.begin() + static_cast<std::ptrdiff_t>(keep));
  for (const auto& [line, text] : lines) edited.at(line - 1) = text;
  return join(edited);
}

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size()))
    s.replace(at, from.size(), to);
  return s;
}

TEST(BvhReader, LineEndingsWhitespaceAndWrappingDoNotMatter) {
  const BvhMotion base = parse_bvh(join(kBase), "base");
  ASSERT_EQ(base.joints.size(), 2u);
  EXPECT_EQ(base.values.size(), 18u);
  EXPECT_EQ(base.values[9], 4);
  const std::string spaces = replace_all(join(kBase), "\t", "    ");
  const std::map<std::string, std::string> variants = {
      {"CRLF", join(kBase, "\r\n")},
      {"CR", join(kBase, "\r")},
      {"spaces", spaces},
      {"tabs everywhere", replace_all(spaces, " ", "\t")},
      {"CRLF, spaces, trailing blanks", replace_all(spaces, "\n", " \t\r\n") + "\r\n\r\n  \r\n"},
      {"UTF-8 byte order mark", "\xEF\xBB\xBF" + join(kBase)},
      {"lower-case keywords",
       replace_all(replace_all(replace_all(join(kBase), "HIERARCHY", "hierarchy"), "Frames:", "FRAMES:"),
                   "CHANNELS 3 Zrotation", "channels 3 zROTATION")},
      {"values all on one line",
       base_with({{19, "1 2 3 10 20 30 40 50 60 4 5 6 -10 -20 -30 -40 -50 -60"}, {20, ""}})},
      {"values one per line",
       base_with({{19, replace_all(kBase[18], " ", "\n")}, {20, replace_all(kBase[19], " ", "\n")}})},
      {"values wrapped mid-frame",
       base_with({{19, "1 2 3 10 20"}, {20, "30 40 50 60 4 5 6\n-10 -20 -30 -40 -50 -60"}})},
      {"explicit plus signs", base_with({{19, "+1 2 3 10 20 30 40 50 +60.0"}})},
      {"braces on the keyword lines",
       replace_all(replace_all(join(kBase), "Hips\n{", "Hips {"), "Chest\n\t{", "Chest{")},
  };
  for (const auto& [name, text] : variants) {
    SCOPED_TRACE(name);
    expect_same(parse_bvh(text, name), base);
  }
}

TEST(BvhReader, DeepNestingToTheLimitWorksWithoutRecursion) {
  // ROOT/JOINT of joint d on line 2 + 4 d: keyword, "{", OFFSET, CHANNELS.
  const auto chain = [](size_t depth) {
    std::string text = "HIERARCHY\n";
    for (size_t d = 0; d < depth; ++d)
      text +=
          (d == 0 ? "ROOT j0" : fmt::format("JOINT j{}", d)) + "\n{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n";
    text += std::string(depth, '}') + "\nMOTION\nFrames: 1\nFrame Time: 0.01\n";
    for (size_t d = 0; d < depth; ++d) text += d == 0 ? "90 " : "0 ";
    return text;
  };
  const BvhMotion m = parse_bvh(chain(kBvhMaxDepth), "deep");
  ASSERT_EQ(m.joints.size(), kBvhMaxDepth);
  expect_near(pose_at(m, 0).position.back(), Vector3d(-999, 1, 0), 1e-9);
  expect_same(parse_bvh(format_bvh(m), "again"), m);
  EXPECT_EQ(parse_error(chain(kBvhMaxDepth + 1)),
            "t.bvh:4002: expected at most 1000 nested joints, found one more 'JOINT'");

  BvhMotion deeper = m;
  deeper.joints.push_back(joint("one_more", static_cast<int>(kBvhMaxDepth) - 1, Vector3d(0, 1, 0)));
  EXPECT_EQ(error_of([&] { format_bvh(deeper); }), "BVH motion: expected at most 1000 nested joints");
}

// A CMU-style skeleton (the joints of the ASF files, their degrees of freedom as channels, CRLF
// line ends), written by a recursive generator independent of format_bvh.
struct CmuJoint {
  std::string name, parent;  // parent "" for the root
  Vector3d offset;
  std::vector<BvhChannel> channels;
  bool end_site;
};

std::vector<CmuJoint> cmu_skeleton() {
  const std::vector<BvhChannel> zyx = {C::Zrotation, C::Yrotation, C::Xrotation}, x = {C::Xrotation},
                                zx = {C::Zrotation, C::Xrotation};
  std::vector<CmuJoint> joints = {
      {"root",
       "",
       Vector3d::Zero(),
       {C::Xposition, C::Yposition, C::Zposition, C::Zrotation, C::Yrotation, C::Xrotation},
       false}};
  for (const std::string side : {"l", "r"}) {
    const double s = side == "l" ? 1 : -1;
    joints.push_back({side + "hipjoint", "root", Vector3d(s * 1.36, -1.91, 0.84), {}, false});
    joints.push_back({side + "femur", side + "hipjoint", Vector3d(s * 2.44, -6.7, 0), zyx, false});
    joints.push_back({side + "tibia", side + "femur", Vector3d(s * 2.6, -7.1, 0), x, false});
    joints.push_back({side + "foot", side + "tibia", Vector3d(0, -0.3, 2.0), zx, false});
    joints.push_back({side + "toes", side + "foot", Vector3d(0, 0, 1.1), x, true});
  }
  const std::vector<std::string> spine = {"lowerback", "upperback", "thorax",
                                          "lowerneck", "upperneck", "head"};
  for (size_t i = 0; i < spine.size(); ++i)
    joints.push_back(
        {spine[i], i == 0 ? "root" : spine[i - 1], Vector3d(0, 2.0, 0.1), zyx, i + 1 == spine.size()});
  for (const std::string side : {"l", "r"}) {
    const double s = side == "l" ? 1 : -1;
    joints.push_back(
        {side + "clavicle", "thorax", Vector3d(s * 0.5, 1.9, -0.3), {C::Zrotation, C::Yrotation}, false});
    joints.push_back({side + "humerus", side + "clavicle", Vector3d(s * 3.5, 0.5, 0), zyx, false});
    joints.push_back({side + "radius", side + "humerus", Vector3d(s * 5.0, 0, 0), x, false});
    joints.push_back({side + "wrist", side + "radius", Vector3d(s * 3.3, 0, 0), {C::Yrotation}, false});
    joints.push_back({side + "hand", side + "wrist", Vector3d(s * 1.7, 0, 0), zx, false});
    joints.push_back({side + "fingers", side + "hand", Vector3d(s * 0.7, 0, 0), x, true});
    joints.push_back({side + "thumb", side + "hand", Vector3d(s * 0.5, 0, 0.5), zx, true});
  }
  return joints;
}

std::string cmu_text(const std::vector<CmuJoint>& joints, int64_t frames, const std::vector<double>& values) {
  std::string text = "HIERARCHY\r\n";
  const std::function<void(size_t, size_t)> emit = [&](size_t j, size_t depth) {
    const std::string tab(depth, '\t');
    const CmuJoint& cj = joints[j];
    text += tab + (depth == 0 ? "ROOT " : "JOINT ") + cj.name + "\r\n" + tab + "{\r\n";
    text += fmt::format("{}\tOFFSET {} {} {}\r\n{}\tCHANNELS {}", tab, cj.offset.x(), cj.offset.y(),
                        cj.offset.z(), tab, cj.channels.size());
    for (BvhChannel c : cj.channels) text += " " + std::string(bvh_channel_name(c));
    text += "\r\n";
    for (size_t k = 0; k < joints.size(); ++k)
      if (joints[k].parent == cj.name) emit(k, depth + 1);
    if (cj.end_site)
      text += tab + "\tEnd Site\r\n" + tab + "\t{\r\n" + tab + "\t\tOFFSET 0 0.5 0\r\n" + tab + "\t}\r\n";
    text += tab + "}\r\n";
  };
  emit(0, 0);
  text += fmt::format("MOTION\r\nFrames: {}\r\nFrame Time: 0.00833333\r\n", frames);
  const size_t k = values.size() / static_cast<size_t>(frames);
  for (size_t i = 0; i < values.size(); ++i)
    text += fmt::format("{}{}", values[i], (i + 1) % k == 0 ? "\r\n" : " ");
  return text;
}

TEST(BvhReader, CmuStyleSkeleton) {
  const std::vector<CmuJoint> cmu = cmu_skeleton();
  ASSERT_EQ(cmu.size(), 31u);
  size_t k = 0;
  for (const CmuJoint& j : cmu) k += j.channels.size();
  const int64_t frames = 600;
  // Frame 0: rest pose at root position (1, 2, 3); frame 1: root Yrotation 90; frame 2: ltibia
  // Xrotation 90; later frames: random angles.
  std::vector<double> values(k * frames, 0.0);
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> angle(-170, 170);
  for (size_t i = 3 * k; i < values.size(); ++i) values[i] = angle(rng);
  for (int f = 0; f < 3; ++f)
    std::copy_n(std::vector<double>{1, 2, 3}.begin(), 3, values.begin() + f * static_cast<int64_t>(k));
  values[k + 4] = 90;          // root: X Y Z position, Z Y X rotation
  values[2 * k + 6 + 3] = 90;  // ltibia's channel follows root (6) and lfemur (3); lhipjoint has none
  const BvhMotion m = parse_bvh(cmu_text(cmu, frames, values), "cmu.bvh");

  ASSERT_EQ(m.joints.size(), cmu.size());
  EXPECT_EQ(m.channel_count(), static_cast<int64_t>(k));
  EXPECT_EQ(m.frames, frames);
  EXPECT_NEAR(m.frame_time_s, 1.0 / 120, 1e-8);
  std::map<std::string, size_t> index;
  for (size_t j = 0; j < m.joints.size(); ++j) index[m.joints[j].name] = j;
  std::vector<Vector3d> rest(cmu.size());  // rest positions: offsets summed along each chain
  for (const CmuJoint& cj : cmu) {
    SCOPED_TRACE(cj.name);
    ASSERT_EQ(index.count(cj.name), 1u);
    const BvhJoint& j = m.joints[index[cj.name]];
    EXPECT_EQ(j.parent, cj.parent.empty() ? -1 : static_cast<int>(index.at(cj.parent)));
    EXPECT_EQ(j.channels, cj.channels);
    EXPECT_EQ(j.end_site.has_value(), cj.end_site);
    rest[index[cj.name]] =
        (j.parent < 0 ? Vector3d(1, 2, 3) : rest[static_cast<size_t>(j.parent)]) + cj.offset;
  }
  EXPECT_EQ(m.first_channel(index["ltibia"]), 9);

  const BvhPose p0 = pose_at(m, 0), p1 = pose_at(m, 1), p2 = pose_at(m, 2);
  for (size_t j = 0; j < m.joints.size(); ++j) {
    SCOPED_TRACE(m.joints[j].name);
    expect_near(p0.position[j], rest[j], 1e-9);
    const Vector3d c = rest[j] - Vector3d(1, 2, 3);  // Ry(90) maps (x, y, z) to (z, y, -x)
    expect_near(p1.position[j], Vector3d(1 + c.z(), 2 + c.y(), 3 - c.x()), 1e-9);
  }
  const size_t tibia = index["ltibia"], foot = index["lfoot"];  // Rx(90) maps (x, y, z) to (x, -z, y)
  const Vector3d o = m.joints[foot].offset;
  expect_near(p2.position[foot], p2.position[tibia] + Vector3d(o.x(), -o.z(), o.y()), 1e-9);
  expect_near(p2.position[index["rfoot"]], rest[index["rfoot"]], 1e-9);

  for (int64_t f = 3; f < frames; f += 37) {  // rigid bones under any angles
    const BvhPose p = pose_at(m, f);
    for (size_t j = 1; j < m.joints.size(); ++j)
      EXPECT_NEAR((p.position[j] - p.position[static_cast<size_t>(m.joints[j].parent)]).norm(),
                  m.joints[j].offset.norm(), 1e-9);
  }
}

// ---------------------------------------------------------------- malformed files

struct Malformed {
  std::string what, text;
  int64_t line;
  std::string expected;  // the message after "t.bvh:LINE: "
};

TEST(BvhReader, MalformedFilesNameTheLineAndWhatWasExpected) {
  const std::string counts = "expected 18 values for 2 frames of 9 channels, found ";
  const std::string finite_time = "expected a frame time in seconds (a finite number >= 1e-6), found ";
  const std::string channel_name =
      "expected a channel name (Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation), found ";
  const int64_t max_frames = std::numeric_limits<int64_t>::max() / 9;
  const std::vector<Malformed> cases = {
      {"empty file", "", 1, "expected 'HIERARCHY', found end of file"},
      {"no HIERARCHY", base_with({{1, ""}}), 2, "expected 'HIERARCHY', found 'ROOT'"},
      {"no '{' after ROOT", base_with({{3, ""}}), 4, "expected '{', found 'OFFSET'"},
      {"no '}' for a joint", base_with({{14, ""}}), 16,
       "expected 'JOINT', 'End Site' or '}', found 'MOTION'"},
      {"ends inside the hierarchy", base_with({}, 14), 14,
       "expected 'JOINT', 'End Site' or '}', found end of file"},
      {"no MOTION", base_with({}, 15), 15, "expected 'ROOT' or 'MOTION', found end of file"},
      {"a stray '}'", base_with({{16, "}"}}), 16, "expected 'ROOT' or 'MOTION', found '}'"},
      {"unknown keyword", base_with({{6, "\tJIONT Chest"}}), 6,
       "expected 'JOINT', 'End Site' or '}', found 'JIONT'"},
      {"empty hierarchy", "HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 0.1\n", 2,
       "expected 'ROOT', found 'MOTION'"},
      {"no joint name", base_with({{6, "\tJOINT"}}), 7, "expected a joint name, found '{'"},
      {"invalid UTF-8 in a joint name", base_with({{6, "\tJOINT Ch\xffst"}}), 6,
       "expected a joint name in valid UTF-8, found 'Ch\\xffst': byte 2 (0xff) is not valid UTF-8"},
      {"repeated joint name", base_with({{6, "\tJOINT Hips"}}), 6,
       "expected a unique joint name, found 'Hips' again (first on line 2)"},
      {"no OFFSET", base_with({{8, ""}}), 9, "expected 'OFFSET', found 'CHANNELS'"},
      {"OFFSET not a number", base_with({{8, "OFFSET 0 1O 0"}}), 8,
       "expected OFFSET y of joint 'Chest' (a finite number), found '1O'"},
      {"OFFSET nan", base_with({{12, "OFFSET 0 5 nan"}}), 12,
       "expected OFFSET z of the End Site of 'Chest' (a finite number), found 'nan'"},
      {"OFFSET too short", base_with({{8, "OFFSET 0 10"}}), 9,
       "expected OFFSET z of joint 'Chest' (a finite number), found 'CHANNELS'"},
      {"bad channel name", base_with({{9, "CHANNELS 3 Zrotation Xrot Yrotation"}}), 9,
       channel_name + "'Xrot'"},
      {"fewer channels than declared", base_with({{9, "CHANNELS 4 Zrotation Xrotation Yrotation"}}), 9,
       "expected 4 channel names after CHANNELS 4, found 3"},
      {"more channels than declared", base_with({{9, "CHANNELS 2 Zrotation Xrotation Yrotation"}}), 9,
       "expected 2 channel names after CHANNELS 2, found more: 'Yrotation'"},
      {"channel count not a number", base_with({{9, "CHANNELS three Zrotation"}}), 9,
       "expected a channel count from 0 to 6, found 'three'"},
      {"channel count 7", base_with({{9, "CHANNELS 7 Zrotation"}}), 9,
       "expected a channel count from 0 to 6, found '7'"},
      {"repeated channel", base_with({{9, "CHANNELS 3 Zrotation Xrotation zrotation"}}), 9,
       "expected each channel once in joint 'Chest', found a second zrotation"},
      {"End without Site", base_with({{10, "End Sight"}}), 10, "expected 'Site' after 'End', found 'Sight'"},
      {"two End Sites", base_with({{14, "End Site { OFFSET 0 1 0 } }"}}), 14,
       "expected one End Site per joint, found a second one in 'Chest'"},
      {"no Frames:", base_with({{17, "Frame: 2"}}), 17, "expected 'Frames:', found 'Frame:'"},
      {"negative frames", base_with({{17, "Frames: -1"}}), 17,
       "expected a frame count (an integer >= 0), found '-1'"},
      {"fractional frames", base_with({{17, "Frames: 2.5"}}), 17,
       "expected a frame count (an integer >= 0), found '2.5'"},
      {"frames beyond int64", base_with({{17, "Frames: 99999999999999999999"}}), 17,
       "expected a frame count (an integer >= 0), found '99999999999999999999'"},
      {"frames x channels beyond int64", base_with({{17, "Frames: 9223372036854775807"}}), 17,
       fmt::format("expected at most {} frames of 9 channels, found '9223372036854775807'", max_frames)},
      {"huge frame count, few values", base_with({{17, "Frames: 1000000000000"}}), 20,
       "expected 9000000000000 values for 1000000000000 frames of 9 channels, found 18"},
      {"no Frame Time:", base_with({{18, ""}}), 19, "expected 'Frame Time:', found '1'"},
      {"ends after Frames:", base_with({}, 17), 17, "expected 'Frame Time:', found end of file"},
      {"frame time 0", base_with({{18, "Frame Time: 0"}}), 18, finite_time + "'0'"},
      {"frame time negative", base_with({{18, "Frame Time: -0.01"}}), 18, finite_time + "'-0.01'"},
      {"frame time nan", base_with({{18, "Frame Time: nan"}}), 18, finite_time + "'nan'"},
      // Found by fuzz_bvh: positive but below what format_bvh writes (it printed as 0).
      {"frame time 4e-87", base_with({{18, "Frame Time: 4e-87"}}), 18, finite_time + "'4e-87'"},
      {"frame time below 1e-6", base_with({{18, "Frame Time: 0.0000009"}}), 18, finite_time + "'0.0000009'"},
      {"frame time inf", base_with({{18, "Frame Time: inf"}}), 18, finite_time + "'inf'"},
      {"frame time overflows", base_with({{18, "Frame Time: 1e999"}}), 18, finite_time + "'1e999'"},
      {"value nan", base_with({{20, "4 5 nan -10 -20 -30 -40 -50 -60"}}), 20,
       "expected frame 1 channel 2 ('Hips' Zposition, a finite number), found 'nan'"},
      {"value -inf", base_with({{19, "1 2 3 10 20 30 40 -inf 60"}}), 19,
       "expected frame 0 channel 7 ('Chest' Xrotation, a finite number), found '-inf'"},
      {"value with decimal comma", base_with({{19, "1 2 3 10 20,5 30 40 50 60"}}), 19,
       "expected frame 0 channel 4 ('Hips' Xrotation, a finite number), found '20,5'"},
      {"value 1.0.0", base_with({{20, "1.0.0"}}), 20,
       "expected frame 1 channel 0 ('Hips' Xposition, a finite number), found '1.0.0'"},
      {"too few values in a row", base_with({{20, "4 5 6 -10 -20 -30 -40 -50"}}), 20, counts + "17"},
      {"a row missing", base_with({}, 19), 19, counts + "9"},
      {"no values", base_with({}, 18), 18, counts + "0"},
      {"too many values", base_with({{20, kBase[19] + " 7"}}), 20, counts + "more: '7'"},
      {"text after the values", join(kBase) + "\nEND\n", 22, counts + "more: 'END'"},
      {"a NUL byte", base_with({{3, std::string("{\0", 2)}}), 3,
       "expected text, found byte 0x00 (is this a binary file?)"},
      {"gzip data", std::string("\x1f\x8b\x08\x00\x00\x00", 6), 1,
       "expected text, found byte 0x1f (is this a binary file?)"},
      {"UTF-16", std::string("\xff\xfeH\0I\0", 6), 1,
       "expected text, found byte 0x00 (is this a binary file?)"},
      {"CRLF keeps line numbers",
       replace_all(base_with({{9, "CHANNELS 3 Zrotation Xrot Yrotation"}}), "\n", "\r\n"), 9,
       channel_name + "'Xrot'"},
      {"CR keeps line numbers", replace_all(base_with({{12, "OFFSET 0 5 nan"}}), "\n", "\r"), 12,
       "expected OFFSET z of the End Site of 'Chest' (a finite number), found 'nan'"},
      {"a long token is cut", base_with({{6, "\t" + std::string(100, 'A')}}), 6,
       "expected 'JOINT', 'End Site' or '}', found '" + std::string(40, 'A') + "...'"},
  };
  for (const Malformed& c : cases) {
    SCOPED_TRACE(c.what);
    EXPECT_EQ(parse_error(c.text), fmt::format("t.bvh:{}: {}", c.line, c.expected));
  }
}

TEST(BvhReader, EveryTruncationFailsCleanly) {
  // Any prefix of a valid file parses or throws liftkit::Error: never a crash, never garbage.
  const std::string text = format_bvh(small_motion());
  size_t parsed = 0;
  for (size_t n = 0; n < text.size(); ++n) {
    try {
      parse_bvh(text.substr(0, n), "prefix");
      ++parsed;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("prefix:", 0), 0u) << e.what();
    }
  }
  EXPECT_EQ(parsed, 11u);  // only cuts inside the last number, "1234.567890", still leave 18 values
}

}  // namespace
}  // namespace liftkit::motion
