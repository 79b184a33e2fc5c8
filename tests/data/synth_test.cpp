// The synthetic generator: determinism, layout, rigid bodies, floor and camera geometry,
// 2D = projection of 3D, the noise model, and that actions move as their names say.
#include "data/synth.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "data/camera.h"
#include "core/error.h"
#include "data/h36m.h"
#include "data/synth_motion.h"

namespace liftkit::data {
namespace {

constexpr int J = 17;

SynthOptions small(int64_t frames, std::vector<std::string> subjects = {"S1"}) {
  SynthOptions o;
  o.subjects = std::move(subjects);
  o.frames = frames;
  o.seed = 7;
  return o;
}

// One subject, 300 frames (6 s), shared by the read-only tests.
const Dataset& s1_clean() {
  static const Dataset d = synthesize(small(300));
  return d;
}

struct P3 {
  double x, y, z;
};
P3 joint(const FloatArray& pos, int64_t t, int j) {
  const float* p = pos.data() + (t * J + j) * 3;
  return {p[0], p[1], p[2]};
}
double dist(P3 a, P3 b) {
  return std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) +
                   (a.z - b.z) * (a.z - b.z));
}
double bone(const FloatArray& pos, int64_t t, int j) {
  return dist(joint(pos, t, j), joint(pos, t, h36m17_skeleton().parents[size_t(j)]));
}
double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
  return v[v.size() / 2];
}
double root_path_m(const FloatArray& pos) {
  double s = 0;
  for (int64_t t = 1; t < pos.dim(0); ++t) {
    P3 a = joint(pos, t - 1, 0), b = joint(pos, t, 0);
    s += std::hypot(b.x - a.x, b.y - a.y);
  }
  return s;
}
std::vector<double> series(const FloatArray& pos, double (*f)(const FloatArray&, int64_t)) {
  std::vector<double> v;
  for (int64_t t = 0; t < pos.dim(0); ++t) v.push_back(f(pos, t));
  return v;
}
double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = double(a.size());
  const double ma = std::accumulate(a.begin(), a.end(), 0.0) / n;
  const double mb = std::accumulate(b.begin(), b.end(), 0.0) / n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

TEST(Synth, LayoutShapesAndNames) {
  const Dataset& d = s1_clean();
  EXPECT_EQ(d.layout, "h36m17");
  EXPECT_EQ(d.fps, 50.0);
  EXPECT_EQ(d.skeleton.parents, h36m17_skeleton().parents);
  EXPECT_EQ(d.skeleton.joints_left, h36m17_skeleton().joints_left);
  ASSERT_EQ(d.subjects.size(), 1u);
  const Subject& s = d.subjects.at("S1");
  ASSERT_EQ(s.cameras.size(), 4u);
  ASSERT_EQ(s.actions.size(), 30u);
  const auto cams = h36m_cameras("S1");
  for (const auto& type : h36m_action_types()) {
    for (const char* take : {" 1", " 2"}) {
      const std::string name = type + take;
      ASSERT_TRUE(s.actions.count(name)) << name;
      const Action& a = s.actions.at(name);
      ASSERT_TRUE(a.positions_3d.has_value());
      EXPECT_EQ(a.positions_3d->shape, (std::vector<int64_t>{300, J, 3}));
      EXPECT_EQ(a.keypoints_2d.shape, (std::vector<int64_t>{4, 300, J, 2}));
      EXPECT_FALSE(a.confidence_2d.has_value());  // no noise: no detector confidence
      ASSERT_EQ(a.cameras.size(), 4u);
      for (size_t c = 0; c < 4; ++c) EXPECT_EQ(a.cameras[c], cams[c].id);
    }
  }
  Dataset copy = d;
  EXPECT_NO_THROW(validate(copy, "synthetic"));
}

TEST(Synth, AllSevenSubjectsByDefault) {
  SynthOptions o;
  o.frames = 3;
  const Dataset d = synthesize(o);
  EXPECT_EQ(d.subjects.size(), 7u);
  for (const auto& s : h36m_subjects()) EXPECT_TRUE(d.subjects.count(s)) << s;
}

TEST(Synth, BadOptionsThrowNamingTheProblem) {
  try {
    synthesize(small(3, {"S1", "S2"}));
    FAIL() << "expected liftkit::Error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("'S2'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("S11"), std::string::npos) << msg;
  }
  EXPECT_THROW(synthesize(small(0)), Error);
  SynthOptions o = small(3);
  o.fps = 0;
  EXPECT_THROW(synthesize(o), Error);
  o = small(3);
  o.noise_px = -1;
  EXPECT_THROW(synthesize(o), Error);
}

// issue 9, D9: --frames 99999999999 ended in a bare std::bad_alloc.
TEST(Synth, FramesBeyondTheMemoryLimitAreRefusedUpFront) {
  const auto message = [](const SynthOptions& o) {
    try {
      synthesize(o);
    } catch (const UsageError& e) {
      return std::string(e.what());
    }
    return std::string("no UsageError");
  };
  const std::string all = message(small(99999999999, {}));
  EXPECT_NE(all.find("frames 99999999999 is too large"), std::string::npos) << all;
  // 7 subjects x 30 actions x 748 bytes per frame within 8 GiB.
  EXPECT_NE(all.find("7 subject(s) x 30 actions"), std::string::npos) << all;
  EXPECT_NE(all.find("at most 54685 frames per action"), std::string::npos) << all;
  EXPECT_NE(all.find("8 GiB"), std::string::npos) << all;
  // One subject: the limit scales with the number of actions.
  const std::string one = message(small(int64_t{1} << 40));
  EXPECT_NE(one.find("at most 382795 frames per action"), std::string::npos) << one;
  SynthOptions noisy = small(int64_t{1} << 40, {"S1", "S1"});  // a subject listed twice counts once
  noisy.noise_px = 1;
  const std::string n = message(noisy);
  EXPECT_NE(n.find("1 subject(s) x 30 actions at 1020 bytes"), std::string::npos) << n;
}

TEST(H36m, ActionGroupIsTheFirstWordEvenAfterLeadingSpaces) {
  EXPECT_EQ(action_group("Walking 1"), "Walking");
  EXPECT_EQ(action_group("SittingDown"), "SittingDown");
  EXPECT_EQ(action_group(" Walking 1"), "Walking");  // issue 9, D12: was "", an empty group
  EXPECT_EQ(action_group("  "), "  ");
}

TEST(Synth, SameSeedIdenticalDifferentSeedDifferent) {
  SynthOptions o = small(40, {"S5"});
  o.noise_px = 2;
  const Dataset a = synthesize(o), b = synthesize(o);
  o.seed = 8;
  const Dataset c = synthesize(o);
  for (const auto& [name, act] : a.subjects.at("S5").actions) {
    const Action& same = b.subjects.at("S5").actions.at(name);
    EXPECT_EQ(act.positions_3d->values, same.positions_3d->values) << name;
    EXPECT_EQ(act.keypoints_2d.values, same.keypoints_2d.values) << name;
    EXPECT_EQ(act.confidence_2d->values, same.confidence_2d->values) << name;
    EXPECT_NE(act.positions_3d->values, c.subjects.at("S5").actions.at(name).positions_3d->values)
        << name;
  }
}

TEST(Synth, SubjectDoesNotDependOnWhatElseIsGenerated) {
  const Dataset alone = synthesize(small(20, {"S9"}));
  const Dataset both = synthesize(small(20, {"S1", "S9"}));
  for (const auto& [name, act] : alone.subjects.at("S9").actions)
    EXPECT_EQ(act.keypoints_2d.values, both.subjects.at("S9").actions.at(name).keypoints_2d.values);
}

TEST(Synth, BonesRigidWithinSubjectAndDifferentAcrossSubjects) {
  const Dataset d = synthesize(small(100, {"S1", "S8"}));
  std::map<std::string, std::vector<double>> lengths;
  for (const auto& [subject, s] : d.subjects) {
    for (const auto& [name, act] : s.actions) {
      const FloatArray& pos = *act.positions_3d;
      std::vector<double> first;
      for (int j = 1; j < J; ++j) first.push_back(bone(pos, 0, j));
      for (int64_t t = 1; t < pos.dim(0); ++t)
        for (int j = 1; j < J; ++j)
          ASSERT_NEAR(bone(pos, t, j), first[size_t(j - 1)], 1e-5) << subject << " " << name;
      if (lengths.count(subject)) {
        for (int j = 1; j < J; ++j)
          EXPECT_NEAR(first[size_t(j - 1)], lengths[subject][size_t(j - 1)], 1e-5);
      }
      lengths[subject] = first;
    }
  }
  // Plausible adult proportions (metres): thigh, shin, upper arm, forearm.
  for (const auto& [subject, l] : lengths) {
    EXPECT_GT(l[1], 0.36) << subject;  // RKnee: thigh
    EXPECT_LT(l[1], 0.54) << subject;
    EXPECT_GT(l[2], 0.35) << subject;  // RFoot: shin
    EXPECT_LT(l[2], 0.53) << subject;
    EXPECT_GT(l[14], 0.22) << subject;  // RElbow: upper arm
    EXPECT_LT(l[14], 0.34) << subject;
    EXPECT_GT(l[15], 0.19) << subject;  // RWrist: forearm
    EXPECT_LT(l[15], 0.31) << subject;
  }
  double largest = 0;
  for (size_t j = 0; j + 1 < J; ++j)
    largest = std::max(largest, std::abs(lengths["S1"][j] - lengths["S8"][j]));
  EXPECT_GT(largest, 0.01);  // subjects differ by centimetres somewhere
}

TEST(Synth, FeetOnTheFloorAndPeopleInsideTheCaptureVolume) {
  for (const auto& [name, act] : s1_clean().subjects.at("S1").actions) {
    const FloatArray& pos = *act.positions_3d;
    for (int64_t t = 0; t < pos.dim(0); ++t) {
      const double lowest_ankle = std::min(joint(pos, t, 3).z, joint(pos, t, 6).z);
      ASSERT_GT(lowest_ankle, 0.05) << name << " frame " << t;
      ASSERT_LT(lowest_ankle, 0.12) << name << " frame " << t;
      for (int j = 0; j < J; ++j) {
        const P3 p = joint(pos, t, j);
        ASSERT_GT(p.z, 0.0) << name;
        ASSERT_LT(p.z, 2.3) << name;
        ASSERT_LT(std::hypot(p.x, p.y - 0.25), 2.2) << name;
      }
    }
    // Standing actions: the head is 1.4-1.85 m up.
    if (action_group(name) == "Waiting") {
      EXPECT_GT(joint(pos, 0, 10).z, 1.4) << name;
      EXPECT_LT(joint(pos, 0, 10).z, 1.85) << name;
    }
  }
}

TEST(Synth, EveryJointInFrontOfEveryCameraAndMostlyInTheImage) {
  const Dataset& d = s1_clean();
  const Subject& s = d.subjects.at("S1");
  for (const auto& [name, act] : s.actions) {
    const FloatArray& pos = *act.positions_3d;
    const size_t n = size_t(pos.dim(0)) * J;
    for (size_t c = 0; c < 4; ++c) {
      const Camera& cam = s.cameras.at(act.cameras[c]);
      std::vector<float> in_cam(n * 3);
      world_to_camera(cam, pos.data(), in_cam.data(), n);
      size_t inside = 0;
      for (size_t i = 0; i < n; ++i) {
        ASSERT_GT(in_cam[3 * i + 2], 0.5f) << name << " camera " << cam.id;
        const float* px = act.keypoints_2d.data() + (c * n + i) * 2;
        inside += px[0] >= 0 && px[0] < cam.res_w && px[1] >= 0 && px[1] < cam.res_h;
      }
      EXPECT_GT(double(inside) / double(n), 0.98) << name << " camera " << cam.id;
    }
  }
}

TEST(Synth, CleanTwoDIsTheProjectionOfThreeD) {
  const Dataset& d = s1_clean();
  const Subject& s = d.subjects.at("S1");
  for (const char* name : {"Walking 1", "Sitting 2", "Greeting 1"}) {
    const Action& act = s.actions.at(name);
    const size_t n = size_t(act.positions_3d->dim(0)) * J;
    for (size_t c = 0; c < 4; ++c) {
      const Camera& cam = s.cameras.at(act.cameras[c]);
      std::vector<float> in_cam(n * 3), px(n * 2);
      world_to_camera(cam, act.positions_3d->data(), in_cam.data(), n);
      project_to_pixels(cam, in_cam.data(), px.data(), n);
      for (size_t i = 0; i < 2 * n; ++i)
        ASSERT_NEAR(act.keypoints_2d.values[c * 2 * n + i], px[i], 1e-3) << name;
    }
  }
}

TEST(Synth, NoiseHasTheRequestedSpreadRareOutliersAndConfidence) {
  SynthOptions o = small(100);
  const Dataset clean = synthesize(o);
  o.noise_px = 2.0;
  const Dataset noisy = synthesize(o);
  double sum2 = 0;
  int64_t inliers = 0, outliers = 0, total = 0;
  for (const auto& [name, act] : noisy.subjects.at("S1").actions) {
    const Action& ref = clean.subjects.at("S1").actions.at(name);
    EXPECT_EQ(act.positions_3d->values, ref.positions_3d->values) << "noise must not move 3D";
    ASSERT_TRUE(act.confidence_2d.has_value());
    EXPECT_EQ(act.confidence_2d->shape, (std::vector<int64_t>{4, 100, J}));
    for (int64_t i = 0; i < act.confidence_2d->numel(); ++i) {
      const double dx =
          act.keypoints_2d.values[size_t(2 * i)] - ref.keypoints_2d.values[size_t(2 * i)];
      const double dy =
          act.keypoints_2d.values[size_t(2 * i + 1)] - ref.keypoints_2d.values[size_t(2 * i + 1)];
      const double conf = act.confidence_2d->values[size_t(i)];
      ASSERT_GE(conf, 0.0);
      ASSERT_LE(conf, 1.0);
      ++total;
      if (std::hypot(dx, dy) > 12) {  // 6 sigma: only an outlier (>= 20 px) gets this far
        ++outliers;
        ASSERT_LT(conf, 0.6) << name;
      } else {
        ++inliers;
        sum2 += dx * dx + dy * dy;
        ASSERT_GE(conf, 0.9) << name;
      }
    }
  }
  const double std_px = std::sqrt(sum2 / (2.0 * double(inliers)));
  EXPECT_NEAR(std_px, 2.0, 0.1);
  const double outlier_fraction = double(outliers) / double(total);
  EXPECT_GT(outlier_fraction, 0.005);
  EXPECT_LT(outlier_fraction, 0.02);
}

TEST(Synth, WalkingTravelsAndSittingStaysLow) {
  const Subject& s = s1_clean().subjects.at("S1");
  auto hip_median = [&](const std::string& name) {
    return median(series(*s.actions.at(name).positions_3d,
                         [](const FloatArray& p, int64_t t) { return joint(p, t, 0).z; }));
  };
  for (const char* name : {"Walking 1", "Walking 2", "WalkTogether 1", "WalkTogether 2"}) {
    EXPECT_GT(root_path_m(*s.actions.at(name).positions_3d), 4.0) << name;  // 6 s at > 0.8 m/s
    EXPECT_GT(hip_median(name), 0.8) << name;
  }
  for (const char* name : {"Sitting 1", "Sitting 2", "Eating 1", "Eating 2", "Posing 1"}) {
    EXPECT_LT(root_path_m(*s.actions.at(name).positions_3d), 1.0) << name;
  }
  for (const char* name : {"Sitting 1", "Sitting 2", "Eating 1", "Eating 2"}) {
    EXPECT_LT(hip_median(name), 0.7) << name;  // on a chair: hip ~0.5 m up
    EXPECT_GT(hip_median(name), 0.35) << name;
  }
  for (const char* name : {"Waiting 1", "Waiting 2", "Phoning 1"})
    EXPECT_GT(hip_median(name), 0.85);
}

TEST(Synth, SittingDownGoesDownAndUp) {
  const Dataset d = synthesize(small(600));
  for (const char* name : {"SittingDown 1", "SittingDown 2"}) {
    const auto hip = series(*d.subjects.at("S1").actions.at(name).positions_3d,
                            [](const FloatArray& p, int64_t t) { return joint(p, t, 0).z; });
    EXPECT_LT(*std::min_element(hip.begin(), hip.end()), 0.65) << name;
    EXPECT_GT(*std::max_element(hip.begin(), hip.end()), 0.85) << name;
  }
}

TEST(Synth, WalkingGaitLegsInAntiphaseArmsCounterSwing) {
  const FloatArray& pos = *s1_clean().subjects.at("S1").actions.at("Walking 1").positions_3d;
  // Forward offset of a joint from the root, along the direction of travel.
  auto forward_of = [&](int j) {
    std::vector<double> v;
    for (int64_t t = 1; t + 1 < pos.dim(0); ++t) {
      const P3 a = joint(pos, t - 1, 0), b = joint(pos, t + 1, 0), r = joint(pos, t, 0),
               p = joint(pos, t, j);
      const double dx = b.x - a.x, dy = b.y - a.y, n = std::hypot(dx, dy);
      v.push_back(((p.x - r.x) * dx + (p.y - r.y) * dy) / n);
    }
    return v;
  };
  const auto left_ankle = forward_of(6), right_ankle = forward_of(3), left_wrist = forward_of(13);
  EXPECT_LT(correlation(left_ankle, right_ankle), -0.5);
  EXPECT_LT(correlation(left_wrist, left_ankle), -0.5);
}

TEST(Synth, GesturesReachWhereTheActionSays) {
  const Subject& s = s1_clean().subjects.at("S1");
  for (const char* name : {"Phoning 1", "Phoning 2"}) {  // a hand at the head most of the time
    const FloatArray& p = *s.actions.at(name).positions_3d;
    std::vector<double> d;
    for (int64_t t = 0; t < p.dim(0); ++t)
      d.push_back(
          std::min(dist(joint(p, t, 13), joint(p, t, 9)), dist(joint(p, t, 16), joint(p, t, 9))));
    EXPECT_LT(median(d), 0.2) << name;
  }
  for (const char* name : {"Walking 1", "Walking 2"}) {  // hands swing well below
    const FloatArray& p = *s.actions.at(name).positions_3d;
    std::vector<double> d;
    for (int64_t t = 0; t < p.dim(0); ++t)
      d.push_back(
          std::min(dist(joint(p, t, 13), joint(p, t, 9)), dist(joint(p, t, 16), joint(p, t, 9))));
    EXPECT_GT(median(d), 0.3) << name;
  }
}

TEST(Synth, DifferentActionsLookDifferent) {
  // Per action: mean height of each joint over the root, and how much each joint moves.
  const Subject& s = s1_clean().subjects.at("S1");
  std::map<std::string, std::vector<double>> feature;
  for (const auto& [name, act] : s.actions) {
    const FloatArray& p = *act.positions_3d;
    const double T = double(p.dim(0));
    std::vector<double> f;
    for (int j = 0; j < J; ++j) {
      double mz = 0, m[3] = {0, 0, 0}, m2 = 0;
      for (int64_t t = 0; t < p.dim(0); ++t) {
        const P3 r = joint(p, t, 0), q = joint(p, t, j);
        const double rel[3] = {q.x - r.x, q.y - r.y, q.z - r.z};
        mz += rel[2];
        for (int k = 0; k < 3; ++k) m[k] += rel[k], m2 += rel[k] * rel[k];
      }
      f.push_back(mz / T);
      f.push_back(
          std::sqrt(std::max(0.0, m2 / T - (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]) / (T * T))));
    }
    feature[name] = f;
  }
  for (const auto& [a, fa] : feature) {
    for (const auto& [b, fb] : feature) {
      if (action_group(a) == action_group(b)) continue;
      double d2 = 0;
      for (size_t i = 0; i < fa.size(); ++i) d2 += (fa[i] - fb[i]) * (fa[i] - fb[i]);
      EXPECT_GT(std::sqrt(d2), 0.03) << a << " vs " << b;
    }
  }
}

TEST(SynthRng, UsesTheStandardMersenneTwisterAndItsOwnDistributions) {
  // The C++ standard fixes mt19937_64's 10000th output for the default seed 5489.
  synth::Rng rng(5489);
  for (int i = 0; i < 9999; ++i) rng.bits();
  EXPECT_EQ(rng.bits(), 9981545732273789042ull);

  synth::Rng r(3);
  double sum = 0, sum2 = 0, lo = 1, hi = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double z = r.normal();
    sum += z;
    sum2 += z * z;
    const double u = r.uniform();
    lo = std::min(lo, u);
    hi = std::max(hi, u);
  }
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(std::sqrt(sum2 / n), 1.0, 0.01);
  EXPECT_GE(lo, 0.0);
  EXPECT_LT(hi, 1.0);
  EXPECT_NE(synth::stream_seed(1, {"ab", "c"}), synth::stream_seed(1, {"a", "bc"}));
  EXPECT_NE(synth::stream_seed(1, {"x"}), synth::stream_seed(2, {"x"}));
}

}  // namespace
}  // namespace liftkit::data
