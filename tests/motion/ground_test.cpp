// level_on_ground (motion/ground.h): a synthetic walk seen by a tilted Human3.6M camera is
// levelled by the camera's own tilt, its floor flattened to y = 0; a motion in place is left alone.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/numbers.h"
#include "data/camera.h"
#include "data/h36m.h"
#include "data/synth.h"
#include "motion/ground.h"

namespace liftkit::motion {
namespace {

// World positions [T, 17, 3] of one synthetic action, in the camera's frame.
data::FloatArray camera_positions(const data::Dataset& ds, const std::string& action, const data::Camera& cam) {
  const data::FloatArray& world = *ds.subjects.at("S1").actions.at(action).positions_3d;
  data::FloatArray out(world.shape);
  data::world_to_camera(cam, world.data(), out.data(), static_cast<size_t>(world.numel() / 3));
  return out;
}

// The spread (standard deviation, metres) of the lower foot's height along `up`.
double foot_height_spread(const data::FloatArray& p, const double up[3]) {
  std::vector<double> h;
  const int64_t T = p.dim(0);
  for (int64_t t = 0; t < T; ++t) {
    double lowest = 1e9;
    for (int j : {data::h36m::kRFoot, data::h36m::kLFoot}) {
      const float* q = p.data() + (t * 17 + j) * 3;
      lowest = std::min(lowest, q[0] * up[0] + q[1] * up[1] + q[2] * up[2]);
    }
    h.push_back(lowest);
  }
  double mean = 0, var = 0;
  for (double v : h) mean += v / static_cast<double>(h.size());
  for (double v : h) var += (v - mean) * (v - mean) / static_cast<double>(h.size());
  return std::sqrt(var);
}

TEST(Ground, LevelsAWalkByTheCamerasTilt) {
  data::SynthOptions o;
  o.subjects = {"S1"};
  o.frames = 300;
  const data::Dataset ds = data::synthesize(o);
  const double camera_up[3] = {0, -1, 0};
  int cameras = 0;
  for (const auto& [id, cam] : ds.subjects.at("S1").cameras) {
    data::FloatArray p = camera_positions(ds, "Walking 1", cam);
    // The true tilt: the world's up (z) in the camera's frame against the camera's up (-y).
    const float up_world[3] = {cam.translation[0], cam.translation[1], cam.translation[2] + 1.0f};
    float up[3];
    data::world_to_camera(cam, up_world, up, 1);
    const double true_tilt = std::acos(-up[1] / std::sqrt(up[0] * up[0] + up[1] * up[1] + up[2] * up[2])) * kRadToDeg;
    const double before = foot_height_spread(p, camera_up);
    const GroundReport r = level_on_ground(p);
    ASSERT_TRUE(r.levelled) << id << ": " << r.reason;
    EXPECT_NEAR(r.tilt_deg, true_tilt, 1.0) << id;
    EXPECT_GT(true_tilt, 3.0) << id;  // Human3.6M's cameras look down at the floor
    const double after = foot_height_spread(p, camera_up);
    EXPECT_LT(after, 0.5 * before) << id << ": the floor is not flat after levelling";
    EXPECT_LT(after, 0.03) << id;
    // The floor at height 0: the lower foot's mean height (along up = -y) is about 0.
    double mean = 0;
    for (int64_t t = 0; t < p.dim(0); ++t) {
      const float* f = p.data() + t * 17 * 3;
      mean += -std::max(f[data::h36m::kRFoot * 3 + 1], f[data::h36m::kLFoot * 3 + 1]) / static_cast<double>(p.dim(0));
    }
    EXPECT_NEAR(mean, 0.0, 0.02) << id;
    EXPECT_NE(describe_ground(r, true).find("levelled"), std::string::npos);
    ++cameras;
  }
  EXPECT_EQ(cameras, 4);
}

TEST(Ground, LeavesAMotionInPlaceAlone) {
  data::SynthOptions o;
  o.subjects = {"S1"};
  o.frames = 50;
  const data::Dataset ds = data::synthesize(o);
  const data::Camera& cam = ds.subjects.at("S1").cameras.begin()->second;
  data::FloatArray p = camera_positions(ds, "Walking 1", cam);
  for (int64_t t = 1; t < p.dim(0); ++t)  // every frame the first one: the feet never move
    std::copy_n(p.data(), 17 * 3, p.data() + t * 17 * 3);
  const data::FloatArray before = p;
  const GroundReport r = level_on_ground(p);
  EXPECT_FALSE(r.levelled);
  EXPECT_NE(r.reason.find("too little floor"), std::string::npos) << r.reason;
  EXPECT_EQ(p.values, before.values);
  EXPECT_NE(describe_ground(r, true).find("not levelled"), std::string::npos);
  EXPECT_NE(describe_ground(r, false).find("off"), std::string::npos);
}

}  // namespace
}  // namespace liftkit::motion
