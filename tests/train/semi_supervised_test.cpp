// The trajectory model's and semi-supervision's pieces (train/semi_supervised.h): the
// projection against the data layer's own camera model and hand-computed answers, its
// gradient against finite differences, the dataset's 2D reproduced from its 3D, the loss
// terms' known values, the unlabelled stream's state, and mirrored chunks' cameras.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/error.h"
#include "data/camera.h"
#include "data/h36m.h"
#include "data/sampler.h"
#include "data/synth.h"
#include "train/semi_supervised.h"
#include "train/step.h"

namespace liftkit::train {
namespace {

data::Camera test_camera() {
  data::Camera c = data::h36m_cameras("S1")[0];  // published intrinsics, with distortion
  return c;
}

// [n, 3] camera-frame points in front of the camera, within the image.
std::vector<float> some_points() {
  return {0.0f, 0.0f, 5.0f, 0.4f, -0.3f, 4.0f, -0.8f, 0.6f, 6.5f, 1.1f, 0.9f, 3.2f, -0.2f, -1.0f, 5.5f};
}

TEST(Projection, ZeroDistortionIsThePinholeProjection) {
  const std::vector<float> pts = some_points();
  const int64_t n = static_cast<int64_t>(pts.size() / 3);
  // f = (2.2, 2.1), c = (0.05, -0.02), no distortion.
  const std::vector<float> cam{2.2f, 2.1f, 0.05f, -0.02f, 0, 0, 0, 0, 0};
  const auto x = torch::tensor(pts).view({1, n, 3});
  const auto k = torch::tensor(cam).view({1, 9});
  for (bool linear : {false, true}) {
    const auto y = project_to_2d(x, k, linear);
    ASSERT_EQ(y.sizes(), (std::vector<int64_t>{1, n, 2}));
    for (int64_t i = 0; i < n; ++i) {
      const double X = pts[i * 3], Y = pts[i * 3 + 1], Z = pts[i * 3 + 2];
      EXPECT_NEAR(y[0][i][0].item<double>(), 2.2 * X / Z + 0.05, 1e-6) << i;
      EXPECT_NEAR(y[0][i][1].item<double>(), 2.1 * Y / Z - 0.02, 1e-6) << i;
    }
  }
}

TEST(Projection, KnownDistortionGivesItsKnownAnswer) {
  // One point by hand: x = (0.5, 0.25) at Z = 1, k1 = 0.1, p = (0.01, 0.02), f = 1, c = 0.
  // r2 = 0.3125, radial = 1.03125, tan = 0.005 + 0.005 = 0.01;
  // x' = 0.5 * 1.04125 + 0.01 * 0.3125 = 0.5237500, y' = 0.25 * 1.04125 + 0.02 * 0.3125 = 0.2665625.
  const auto x = torch::tensor({0.5f, 0.25f, 1.0f}).view({1, 1, 3});
  const auto k = torch::tensor({1.0f, 1.0f, 0.0f, 0.0f, 0.1f, 0.0f, 0.0f, 0.01f, 0.02f}).view({1, 9});
  const auto y = project_to_2d(x, k);
  EXPECT_NEAR(y[0][0][0].item<double>(), 0.52375, 1e-6);
  EXPECT_NEAR(y[0][0][1].item<double>(), 0.2665625, 1e-6);
  // The linear projection ignores the distortion.
  const auto l = project_to_2d(x, k, /*linear=*/true);
  EXPECT_NEAR(l[0][0][0].item<double>(), 0.5, 1e-7);
  EXPECT_NEAR(l[0][0][1].item<double>(), 0.25, 1e-7);
}

TEST(Projection, AgreesWithTheDataLayersCameraModel) {
  // data::project_to_pixels (pixels, double arithmetic) then normalised, against the torch
  // projection with data::normalized_intrinsics, for every published camera of a subject.
  const std::vector<float> pts = some_points();
  const int64_t n = static_cast<int64_t>(pts.size() / 3);
  for (const data::Camera& cam : data::h36m_cameras("S9")) {
    std::vector<float> px(static_cast<size_t>(n * 2));
    data::project_to_pixels(cam, pts.data(), px.data(), static_cast<size_t>(n));
    data::normalize_screen_coordinates(px.data(), static_cast<size_t>(n), cam.res_w, cam.res_h);
    const auto intr = data::normalized_intrinsics(cam);
    const auto y = project_to_2d(torch::tensor(pts).view({1, n, 3}),
                                 torch::tensor(std::vector<float>(intr.begin(), intr.end())).view({1, 9}));
    for (int64_t i = 0; i < n; ++i)
      for (int d = 0; d < 2; ++d) EXPECT_NEAR(y[0][i][d].item<double>(), px[i * 2 + d], 2e-6) << cam.id << " " << i;
  }
}

TEST(Projection, GradientMatchesFiniteDifferences) {
  const data::Camera cam = test_camera();
  const auto intr = data::normalized_intrinsics(cam);
  auto k = torch::tensor(std::vector<float>(intr.begin(), intr.end())).to(torch::kFloat64).view({1, 9});
  k[0][4] = 0.3;  // a larger distortion than the published one, so its terms matter
  k[0][7] = 0.05;
  auto x = torch::tensor(some_points()).to(torch::kFloat64).view({1, 5, 3}).requires_grad_(true);
  const auto w = torch::randn({1, 5, 2}, torch::kFloat64);
  auto f = [&](const torch::Tensor& p) { return (project_to_2d(p, k) * w).sum(); };
  f(x).backward();
  const auto grad = x.grad().clone();
  torch::NoGradGuard no_grad;
  const double h = 1e-6;
  for (int64_t i = 0; i < 5; ++i)
    for (int64_t d = 0; d < 3; ++d) {
      auto plus = x.detach().clone(), minus = x.detach().clone();
      plus[0][i][d] += h;
      minus[0][i][d] -= h;
      const double numeric = (f(plus).item<double>() - f(minus).item<double>()) / (2 * h);
      EXPECT_NEAR(grad[0][i][d].item<double>(), numeric, 1e-6 * std::max(1.0, std::fabs(numeric))) << i << "," << d;
    }
}

// Synthetic data without noise: the true pose plus the true root, projected with each
// sequence's own camera, is the 2D input.
TEST(Projection, TruePoseAndTrajectoryReproduceTheDatasets2d) {
  data::SynthOptions o;
  o.subjects = {"S1", "S9"};
  o.frames = 30;
  o.noise_px = 0.0;
  const data::Dataset ds = data::synthesize(o);
  data::SplitOptions split;
  split.subjects = {"S1", "S9"};
  const data::SequenceSet set = data::prepare_sequences(ds, split, "synthetic");
  const int64_t J = set.num_joints;
  double worst = 0;
  for (const data::Sequence& q : set.sequences) {
    const auto pose = torch::from_blob(const_cast<float*>(set.targets_3d.data()) + q.offset * J * 3, {1, q.frames, J, 3});
    const auto root = torch::from_blob(const_cast<float*>(set.root_3d.data()) + q.offset * 3, {1, q.frames, 1, 3});
    const auto in2d = torch::from_blob(const_cast<float*>(set.inputs_2d.data()) + q.offset * J * 2, {1, q.frames, J, 2});
    const auto cam = torch::tensor(std::vector<float>(q.intrinsics.begin(), q.intrinsics.end())).view({1, 9});
    worst = std::max(worst, (project_to_2d(pose + root, cam) - in2d).abs().max().item<double>());
  }
  // Float32 throughout: ~1e-6 of the image half-width (~0.0005 px).
  EXPECT_LT(worst, 1e-5);
  // Negative control: the linear projection misses the published distortion.
  const data::Sequence& q = set.sequences[0];
  const auto pose = torch::from_blob(const_cast<float*>(set.targets_3d.data()) + q.offset * J * 3, {1, q.frames, J, 3});
  const auto root = torch::from_blob(const_cast<float*>(set.root_3d.data()) + q.offset * 3, {1, q.frames, 1, 3});
  const auto in2d = torch::from_blob(const_cast<float*>(set.inputs_2d.data()) + q.offset * J * 2, {1, q.frames, J, 2});
  const auto cam = torch::tensor(std::vector<float>(q.intrinsics.begin(), q.intrinsics.end())).view({1, 9});
  EXPECT_GT((project_to_2d(pose + root, cam, true) - in2d).abs().max().item<double>(), 1e-4);
}

// A mirrored chunk's 3D, projected with its (mirrored) camera, is its mirrored 2D input.
TEST(Projection, MirroredChunksCarryMirroredCameras) {
  data::SynthOptions o;
  o.subjects = {"S1"};
  o.frames = 20;
  const data::Dataset ds = data::synthesize(o);
  data::SplitOptions split;
  split.subjects = {"S1"};
  split.action_prefixes = {"Walking"};
  const data::SequenceSet set = data::prepare_sequences(ds, split, "synthetic");
  data::ChunkOptions c;
  c.batch_size = 64;
  c.pad = 2;
  c.augment_flip = true;
  data::ChunkSampler sampler(set, c);
  sampler.start_epoch();
  data::Batch b;
  int flipped_checked = 0;
  const int64_t J = set.num_joints;
  while (sampler.next(b)) {
    ASSERT_EQ(b.roots.size(), static_cast<size_t>(b.size * 3));
    ASSERT_EQ(b.cameras.size(), static_cast<size_t>(b.size * 9));
    const auto inputs = torch::from_blob(b.inputs.data(), {b.size, b.input_frames, J, 2});
    const auto pose = torch::from_blob(b.targets.data(), {b.size, 1, J, 3});
    const auto root = torch::from_blob(b.roots.data(), {b.size, 1, 1, 3});
    const auto cams = torch::from_blob(b.cameras.data(), {b.size, 9});
    const auto err = (project_to_2d(pose + root, cams) - inputs.narrow(1, 2, 1)).abs().amax({1, 2, 3});
    EXPECT_LT(err.max().item<double>(), 1e-5);
    for (int64_t i = 0; i < b.size; ++i) flipped_checked += b.cameras[i * 9 + 2] < 0;  // cx < 0: mirrored
  }
  EXPECT_GT(flipped_checked, 0);
}

TEST(SemiSupervisedLosses, KnownAnswers) {
  // Trajectory: errors 0.3 m at depth 3 and 0.5 m at depth 5 -> weights 1/3, 1/5 -> mean 0.1.
  const auto target = torch::tensor({0.0f, 0.0f, 3.0f, 1.0f, 0.0f, 5.0f}).view({2, 1, 1, 3});
  const auto predicted = torch::tensor({0.3f, 0.0f, 3.0f, 1.0f, 0.5f, 5.0f}).view({2, 1, 1, 3});
  EXPECT_NEAR(weighted_trajectory_loss(predicted, target).item<double>(), 0.1, 1e-6);
  // Bones: a 2-joint chain (parents -1, 0). Labelled bone lengths 1 and 3 (mean 2),
  // unlabelled 2.5 -> |2 - 2.5| = 0.5.
  const std::vector<int> parents{-1, 0};
  const auto labelled = torch::tensor({0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 3.f, 0.f}).view({2, 1, 2, 3});
  const auto unlabelled = torch::tensor({0.f, 0.f, 0.f, 0.f, 0.f, 2.5f}).view({1, 1, 2, 3});
  EXPECT_NEAR(bone_length_penalty(labelled, unlabelled, parents).item<double>(), 0.5, 1e-6);
  EXPECT_NEAR(bone_length_penalty(labelled, labelled, parents).item<double>(), 0.0, 1e-7);
}

TEST(SemiSupervisedLosses, TrajectoryConfigFollowsThePoseModel) {
  RunConfig c;
  c.model.get<models::VideoPose3DOptions>().filter_widths = {3, 3};
  c.model.get<models::VideoPose3DOptions>().channels = 64;
  c.model.get<models::VideoPose3DOptions>().causal = true;
  models::ModelConfig pose_cfg = c.model;
  pose_cfg.joints.num_joints_in = pose_cfg.joints.num_joints_out = 17;
  auto pose = models::make_model(pose_cfg, models::Variant::Training);
  const models::ModelConfig t = trajectory_model_config(c, *pose);
  const auto& o = t.get<models::VideoPose3DOptions>();
  EXPECT_EQ(o.filter_widths, (std::vector<int64_t>{3, 3}));
  EXPECT_EQ(o.channels, 16);  // a quarter of the pose model's
  EXPECT_TRUE(o.causal);
  EXPECT_EQ(t.joints.num_joints_out, 1);
  // A wider trajectory model than the pose model's windows is refused.
  c.trajectory.filter_widths = {3, 3, 3};
  EXPECT_THROW(trajectory_model_config(c, *pose), UsageError);
  // A narrower one is cropped from the pose model's window.
  c.trajectory.filter_widths = {3};
  c.trajectory.channels = 8;
  const models::ModelConfig narrow = trajectory_model_config(c, *pose);
  auto traj = models::make_model(narrow, models::Variant::Training);
  const auto x = torch::randn({2, pose->receptive_field(), 17, 2});
  const auto y = traj->forward(models::crop_window(x, pose->geometry(), traj->geometry()));
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 1, 1, 3}));
}

TEST(UnlabeledStream, StateRestoresTheStreamExactly) {
  data::SynthOptions o;
  o.subjects = {"S5"};
  o.frames = 12;
  const data::Dataset ds = data::synthesize(o);
  data::SplitOptions split;
  split.subjects = {"S5"};
  split.action_prefixes = {"Walking"};
  split.require_3d = false;
  split.read_3d = false;  // the synthetic S5 has 3D: not read
  const data::SequenceSet set = data::prepare_sequences(ds, split, "synthetic");
  EXPECT_FALSE(set.has_3d());
  EXPECT_TRUE(set.root_3d.empty());
  data::ChunkOptions c;
  c.batch_size = 50;  // 2 x 4 x 2 x 12 = 192 chunks: 4 batches per pass
  c.pad = 1;
  c.seed = 11;
  for (int before : {0, 3, 6}) {
    data::EndlessChunkStream a(set, c);
    data::Batch batch;
    for (int i = 0; i < before; ++i) a.next(batch);
    const std::string state = a.state();
    std::vector<std::vector<float>> expected;
    for (int i = 0; i < 7; ++i) {  // across a pass boundary
      a.next(batch);
      EXPECT_TRUE(batch.targets.empty() && batch.roots.empty());
      expected.push_back(batch.inputs);
    }
    data::EndlessChunkStream b(set, c);
    b.set_state(state);
    for (int i = 0; i < 7; ++i) {
      b.next(batch);
      EXPECT_EQ(batch.inputs, expected[static_cast<size_t>(i)]) << before << " " << i;
    }
  }
  data::EndlessChunkStream bad(set, c);
  EXPECT_THROW(bad.set_state("pass x\n1"), Error);
  EXPECT_THROW(bad.set_state("nonsense"), Error);
}

}  // namespace
}  // namespace liftkit::train
