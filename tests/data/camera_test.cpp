// Camera geometry and the Human3.6M tables: hand-derived known answers, an independent
// re-implementation of VideoPose3D's quaternion rotation, and round trips.
#include "data/camera.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <set>

#include "core/error.h"
#include "data/h36m.h"

namespace liftkit::data {
namespace {

Camera plain_camera() {
  Camera c;
  c.id = "test";
  c.res_w = 1000;
  c.res_h = 1002;
  c.focal_length = {1000.0f, 1100.0f};
  c.center = {500.0f, 510.0f};
  c.orientation = {1, 0, 0, 0};
  c.translation = {0, 0, 0};
  return c;
}

// VideoPose3D's qrot: v + 2 (w (u x v) + u x (u x v)), q = (w, u). Written out separately
// from camera.cpp's rotation matrix so the two can disagree.
std::array<double, 3> qrot(const std::array<float, 4>& q, const std::array<double, 3>& v) {
  const double w = q[0], ux = q[1], uy = q[2], uz = q[3];
  const double cx = uy * v[2] - uz * v[1], cy = uz * v[0] - ux * v[2], cz = ux * v[1] - uy * v[0];
  const double ccx = uy * cz - uz * cy, ccy = uz * cx - ux * cz, ccz = ux * cy - uy * cx;
  return {v[0] + 2 * (w * cx + ccx), v[1] + 2 * (w * cy + ccy), v[2] + 2 * (w * cz + ccz)};
}

TEST(Camera, QuaternionOf90DegreesAboutZRotatesXToY) {
  Camera c = plain_camera();
  const float h = float(std::sqrt(0.5));
  c.orientation = {h, 0, 0, h};  // +90 degrees about z, camera -> world
  c.translation = {1, 2, 3};
  const float cam[6] = {1, 0, 0, 0, 0, 1};
  float world[6];
  camera_to_world(c, cam, world, 2);
  // R (1,0,0) = (0,1,0); plus t. R (0,0,1) = (0,0,1); plus t.
  EXPECT_NEAR(world[0], 1.0f, 1e-6);
  EXPECT_NEAR(world[1], 3.0f, 1e-6);
  EXPECT_NEAR(world[2], 3.0f, 1e-6);
  EXPECT_NEAR(world[3], 1.0f, 1e-6);
  EXPECT_NEAR(world[4], 2.0f, 1e-6);
  EXPECT_NEAR(world[5], 4.0f, 1e-6);
  float back[6];
  world_to_camera(c, world, back, 2);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(back[i], cam[i], 1e-6) << i;
}

TEST(Camera, QuaternionOf90DegreesAboutXRotatesYToZ) {
  Camera c = plain_camera();
  const float h = float(std::sqrt(0.5));
  c.orientation = {h, h, 0, 0};
  const float cam[3] = {0, 1, 0};
  float world[3];
  camera_to_world(c, cam, world, 1);
  EXPECT_NEAR(world[0], 0.0f, 1e-6);
  EXPECT_NEAR(world[1], 0.0f, 1e-6);
  EXPECT_NEAR(world[2], 1.0f, 1e-6);
}

TEST(Camera, QuaternionIsNormalisedBeforeUse) {
  Camera unit = plain_camera(), scaled = plain_camera();
  unit.orientation = {0.5f, 0.5f, 0.5f, 0.5f};
  scaled.orientation = {1.0f, 1.0f, 1.0f, 1.0f};  // same rotation, twice the norm
  const float world[3] = {0.3f, -1.2f, 2.5f};
  float a[3], b[3];
  world_to_camera(unit, world, a, 1);
  world_to_camera(scaled, world, b, 1);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(a[i], b[i], 1e-6);
}

TEST(Camera, MatchesVideoPose3DQuaternionConventionOnPublishedCameras) {
  for (const auto& subject : h36m_subjects()) {
    for (const Camera& c : h36m_cameras(subject)) {
      const float p[3] = {0.4f, -0.7f, 1.1f};
      float world[3], cam[3];
      camera_to_world(c, p, world, 1);
      const auto expect_world = qrot(c.orientation, {p[0], p[1], p[2]});
      for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(world[i], expect_world[i] + c.translation[i], 2e-6) << subject << " " << c.id;
      // world -> camera is qrot(q^-1, X - t), q^-1 = (w, -u) for a unit quaternion.
      world_to_camera(c, p, cam, 1);
      const std::array<float, 4> inv = {c.orientation[0], -c.orientation[1], -c.orientation[2],
                                        -c.orientation[3]};
      const auto expect_cam =
          qrot(inv, {double(p[0]) - c.translation[0], double(p[1]) - c.translation[1],
                     double(p[2]) - c.translation[2]});
      for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(cam[i], expect_cam[i], 1e-5) << subject << " " << c.id;
    }
  }
}

TEST(Camera, WorldToCameraToWorldRoundTrip) {
  const Camera c = h36m_cameras("S9")[2];
  std::vector<float> world;
  for (int i = 0; i < 50; ++i)
    world.insert(world.end(), {-1.5f + 0.06f * i, 2.0f - 0.05f * i, 0.04f * i});
  std::vector<float> cam(world.size()), back(world.size());
  world_to_camera(c, world.data(), cam.data(), 50);
  camera_to_world(c, cam.data(), back.data(), 50);
  for (size_t i = 0; i < world.size(); ++i) EXPECT_NEAR(back[i], world[i], 1e-5) << i;
}

TEST(Camera, InPlaceTransformsAreAllowed) {
  const Camera c = h36m_cameras("S1")[0];
  float p[3] = {0.1f, 0.2f, 0.9f}, copy[3];
  world_to_camera(c, p, copy, 1);
  world_to_camera(c, p, p, 1);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(p[i], copy[i]);
}

TEST(Camera, UndistortedPinholeProjectsFocalTimesRatioPlusCentre) {
  const Camera c = plain_camera();
  const float cam[3] = {0.2f, -0.1f, 4.0f};
  float px[2];
  project_to_pixels(c, cam, px, 1);
  EXPECT_NEAR(px[0], 1000.0 * 0.2 / 4 + 500, 1e-4);   // 550
  EXPECT_NEAR(px[1], 1100.0 * -0.1 / 4 + 510, 1e-4);  // 482.5
}

TEST(Camera, DistortionKnownAnswer) {
  Camera c = plain_camera();
  c.focal_length = {1000, 1000};
  c.center = {0, 0};
  c.radial_distortion = {0.1f, 0.01f, 0.001f};
  c.tangential_distortion = {0.002f, 0.003f};
  const float cam[3] = {0.6f, 0.8f, 2.0f};  // x = 0.3, y = 0.4, r2 = 0.25
  float px[2];
  project_to_pixels(c, cam, px, 1);
  // radial = 1 + 0.1*0.25 + 0.01*0.0625 + 0.001*0.015625 = 1.025640625
  // tan = p1 x + p2 y = 0.0006 + 0.0012 = 0.0018
  // x' = 0.3 * 1.027440625 + p1 r2 = 0.3082321875 + 0.0005 = 0.3087321875
  // y' = 0.4 * 1.027440625 + p2 r2 = 0.41097625 + 0.00075 = 0.41172625
  EXPECT_NEAR(px[0], 308.7321875, 1e-3);
  EXPECT_NEAR(px[1], 411.72625, 1e-3);
}

TEST(Camera, ProjectingAPointBehindTheCameraIsABug) {
  const Camera c = plain_camera();
  const float cam[3] = {0.0f, 0.0f, -1.0f};
  float px[2];
  EXPECT_THROW(project_to_pixels(c, cam, px, 1), InternalError);
}

TEST(Camera, NormalizeScreenCoordinatesKnownValues) {
  float xy[6] = {0, 0, 1000, 1002, 500, 501};
  normalize_screen_coordinates(xy, 3, 1000, 1002);
  EXPECT_NEAR(xy[0], -1.0f, 1e-6);
  EXPECT_NEAR(xy[1], -1.002f, 1e-6);
  EXPECT_NEAR(xy[2], 1.0f, 1e-6);
  EXPECT_NEAR(xy[3], 1.002f, 1e-6);
  EXPECT_NEAR(xy[4], 0.0f, 1e-6);
  EXPECT_NEAR(xy[5], 0.0f, 1e-6);
  image_coordinates(xy, 3, 1000, 1002);
  EXPECT_NEAR(xy[2], 1000.0f, 1e-3);
  EXPECT_NEAR(xy[3], 1002.0f, 1e-3);
  EXPECT_NEAR(xy[4], 500.0f, 1e-3);
  EXPECT_NEAR(xy[5], 501.0f, 1e-3);
}

TEST(Camera, NormalizeThenImageCoordinatesRoundTrip) {
  std::vector<float> xy;
  for (int i = 0; i < 40; ++i) xy.insert(xy.end(), {25.0f * i, 1000.0f - 24.5f * i});
  std::vector<float> copy = xy;
  normalize_screen_coordinates(copy.data(), 40, 1000, 1000);
  image_coordinates(copy.data(), 40, 1000, 1000);
  for (size_t i = 0; i < xy.size(); ++i) EXPECT_NEAR(copy[i], xy[i], 1e-3) << i;
}

TEST(H36m, SkeletonLayout) {
  const Skeleton s = h36m17_skeleton();
  ASSERT_EQ(s.num_joints(), 17);
  EXPECT_EQ(s.parents, (std::vector<int>{-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15}));
  EXPECT_EQ(s.joints_left, (std::vector<int>{4, 5, 6, 11, 12, 13}));
  EXPECT_EQ(s.joints_right, (std::vector<int>{1, 2, 3, 14, 15, 16}));
  ASSERT_EQ(s.joint_names.size(), 17u);
  EXPECT_EQ(s.joint_names[0], "Hip");
  EXPECT_EQ(s.joint_names[10], "Head");
  // Mirror pairs are named alike but for the side letter.
  for (size_t i = 0; i < s.joints_left.size(); ++i) {
    const std::string l = s.joint_names[size_t(s.joints_left[i])];
    const std::string r = s.joint_names[size_t(s.joints_right[i])];
    EXPECT_EQ(l[0], 'L');
    EXPECT_EQ(r[0], 'R');
    EXPECT_EQ(l.substr(1), r.substr(1));
  }
  for (int j = 1; j < 17; ++j) EXPECT_LT(s.parents[size_t(j)], j);  // parents come first
}

TEST(H36m, EverySubjectHasTheFourPublishedCameras) {
  const auto subjects = h36m_subjects();
  EXPECT_EQ(subjects, (std::vector<std::string>{"S1", "S5", "S6", "S7", "S8", "S9", "S11"}));
  const std::vector<std::string> ids = {"54138969", "55011271", "58860488", "60457274"};
  const int heights[4] = {1002, 1000, 1000, 1002};
  for (const auto& subject : subjects) {
    const auto cams = h36m_cameras(subject);
    ASSERT_EQ(cams.size(), 4u) << subject;
    for (size_t i = 0; i < 4; ++i) {
      const Camera& c = cams[i];
      EXPECT_EQ(c.id, ids[i]);
      EXPECT_EQ(c.res_w, 1000);
      EXPECT_EQ(c.res_h, heights[i]);
      const auto& q = c.orientation;
      EXPECT_NEAR(std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]), 1.0, 1e-5);
      // Metres, not millimetres: 3.5-5.5 m from the centre, ~1.5 m up.
      const double dist = std::hypot(c.translation[0], c.translation[1]);
      EXPECT_GT(dist, 3.5) << subject << " " << c.id;
      EXPECT_LT(dist, 5.8) << subject << " " << c.id;
      EXPECT_GT(c.translation[2], 1.4);
      EXPECT_LT(c.translation[2], 1.7);
      EXPECT_GT(c.focal_length[0], 1140);
      EXPECT_LT(c.focal_length[0], 1150);
    }
  }
}

TEST(H36m, PublishedValuesSpotCheck) {
  const Camera s1 = h36m_cameras("S1")[0];
  EXPECT_FLOAT_EQ(s1.translation[0], 1.8411070556640625f);
  EXPECT_FLOAT_EQ(s1.translation[1], 4.95528466796875f);
  EXPECT_FLOAT_EQ(s1.translation[2], 1.5634454345703125f);
  EXPECT_FLOAT_EQ(s1.orientation[0], 0.1407056450843811f);
  EXPECT_FLOAT_EQ(s1.center[1], 515.4514770507812f);
  const Camera s11 = h36m_cameras("S11")[3];
  EXPECT_FLOAT_EQ(s11.translation[1], -3.8541689453125f);
  EXPECT_FLOAT_EQ(s11.orientation[3], -0.14715361595153809f);
  EXPECT_FLOAT_EQ(s11.radial_distortion[2], -0.008947807364165783f);
  EXPECT_FLOAT_EQ(s11.tangential_distortion[0], -0.0005872055771760643f);
}

TEST(H36m, CamerasLookAtTheCaptureVolume) {
  for (const auto& subject : h36m_subjects()) {
    for (const Camera& c : h36m_cameras(subject)) {
      // The centre of the capture area, 1 m up, is in front and inside the image.
      const float centre[3] = {0.0f, 0.25f, 1.0f};
      float cam[3], px[2];
      world_to_camera(c, centre, cam, 1);
      EXPECT_GT(cam[2], 3.0f) << subject << " " << c.id;
      EXPECT_LT(cam[2], 7.0f) << subject << " " << c.id;
      project_to_pixels(c, cam, px, 1);
      EXPECT_GT(px[0], 0.2f * c.res_w);
      EXPECT_LT(px[0], 0.8f * c.res_w);
      EXPECT_GT(px[1], 0.2f * c.res_h);
      EXPECT_LT(px[1], 0.8f * c.res_h);
      // The camera's own centre maps to the camera-frame origin.
      world_to_camera(c, c.translation.data(), cam, 1);
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(cam[i], 0.0f, 1e-6);
    }
  }
}

TEST(H36m, UnknownSubjectThrowsListingTheValidOnes) {
  try {
    h36m_cameras("S2");
    FAIL() << "expected liftkit::Error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("S2"), std::string::npos) << msg;
    EXPECT_NE(msg.find("S11"), std::string::npos) << msg;
  }
}

TEST(H36m, ActionNames) {
  const auto types = h36m_action_types();
  const auto shorts = h36m_action_short_names();
  ASSERT_EQ(types.size(), 15u);
  ASSERT_EQ(shorts.size(), 15u);
  EXPECT_EQ(types.front(), "Directions");
  EXPECT_EQ(types.back(), "WalkTogether");
  EXPECT_EQ(shorts[9], "SitD.");
  EXPECT_EQ(std::set<std::string>(types.begin(), types.end()).size(), 15u);
  EXPECT_EQ(action_group("Walking 1"), "Walking");
  EXPECT_EQ(action_group("SittingDown 2"), "SittingDown");
  EXPECT_EQ(action_group("Posing"), "Posing");
  EXPECT_EQ(action_group("WalkDog 1 extra"), "WalkDog");
}

}  // namespace
}  // namespace liftkit::data
