// Known answers for the four protocols, P-MPJPE against Eigen's Umeyama alignment, and
// the shape checks at entry.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <Eigen/Geometry>
#include <cmath>

#include "eval/metrics.h"

namespace liftkit::eval {
namespace {

constexpr int64_t kJ = 17;

// Random poses about 0.5 m across, in mm, float64: [N, J, 3].
torch::Tensor random_poses(int64_t n, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::randn({n, kJ, 3}, torch::kFloat64) * 250.0;
}

// A random rotation per frame, from normalised quaternions: [N, 3, 3] with det +1.
torch::Tensor random_rotations(int64_t n, uint64_t seed) {
  torch::manual_seed(seed);
  const auto q = torch::randn({n, 4}, torch::kFloat64);
  const auto qn = q / q.norm(2, 1, true);
  const auto w = qn.select(1, 0), x = qn.select(1, 1), y = qn.select(1, 2), z = qn.select(1, 3);
  return torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                       2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                       2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)},
                      1)
      .view({n, 3, 3});
}

TEST(Metrics, ConstantTenMillimetreOffsetGivesMpjpeTen) {
  const auto gt = random_poses(20, 1);
  const auto pred = gt + torch::tensor({6.0, 8.0, 0.0}, torch::kFloat64);  // |(6,8,0)| = 10
  EXPECT_NEAR(mpjpe(pred, gt).item<double>(), 10.0, 1e-9);
  const auto per_frame = mpjpe_per_frame(pred, gt);
  ASSERT_EQ(per_frame.sizes(), torch::IntArrayRef({20}));
  EXPECT_TRUE(torch::allclose(per_frame, torch::full({20}, 10.0, torch::kFloat64)));
  // A constant offset moves nothing from frame to frame.
  EXPECT_NEAR(velocity_error(pred, gt).item<double>(), 0.0, 1e-9);
  // Translation is aligned away by P-MPJPE, not by N-MPJPE (scale only).
  EXPECT_NEAR(p_mpjpe(pred, gt).item<double>(), 0.0, 1e-6);
  EXPECT_GT(n_mpjpe(pred, gt).item<double>(), 1.0);
}

TEST(Metrics, SimilarityTransformedCopyHasZeroPMpjpeButNotZeroMpjpe) {
  const int64_t n = 50;
  const auto gt = random_poses(n, 2);
  const auto R = random_rotations(n, 3);
  const auto scale = torch::linspace(0.5, 2.0, n, torch::kFloat64).view({n, 1, 1});
  const auto t = torch::randn({n, 1, 3}, torch::kFloat64) * 1000.0;
  const auto pred = scale * torch::matmul(gt, R) + t;
  EXPECT_LT(p_mpjpe_per_frame(pred, gt).abs().max().item<double>(), 1e-3);
  EXPECT_GT(mpjpe(pred, gt).item<double>(), 100.0);
  // The same in float32, as a caller might pass it.
  EXPECT_LT(p_mpjpe(pred.to(torch::kFloat32), gt.to(torch::kFloat32)).item<float>(), 1e-2f);
}

TEST(Metrics, ReflectedCopyIsNotAlignedAway) {
  const auto gt = random_poses(30, 4);
  const auto mirror = torch::tensor({-1.0, 1.0, 1.0}, torch::kFloat64);
  const auto pred = gt * mirror;  // det -1: no rotation maps it back
  // Random poses are far from planar: the best proper rotation leaves centimetres.
  EXPECT_GT(p_mpjpe_per_frame(pred, gt).min().item<double>(), 10.0);
}

// Eigen::umeyama (least-squares similarity, reflections excluded) is an independent
// implementation of the same alignment.
TEST(Metrics, PMpjpeMatchesEigenUmeyama) {
  const int64_t n = 25;
  const auto gt = random_poses(n, 5);
  const auto noisy = torch::matmul(gt, random_rotations(n, 6)) * 1.3 +
                     torch::randn({n, kJ, 3}, torch::kFloat64) * 40.0;
  // Include reflected poses: the sign correction must agree too.
  const auto pred = torch::cat({noisy, gt.narrow(0, 0, 5) * torch::tensor({1.0, -1.0, 1.0},
                                                                         torch::kFloat64)});
  const auto target = torch::cat({gt, gt.narrow(0, 0, 5)});
  const auto ours = p_mpjpe_per_frame(pred, target);
  for (int64_t f = 0; f < pred.size(0); ++f) {
    Eigen::Matrix<double, 3, Eigen::Dynamic> src(3, kJ), dst(3, kJ);
    for (int64_t j = 0; j < kJ; ++j)
      for (int64_t c = 0; c < 3; ++c) {
        src(c, j) = pred[f][j][c].item<double>();
        dst(c, j) = target[f][j][c].item<double>();
      }
    const Eigen::Matrix4d T = Eigen::umeyama(src, dst, /*with_scaling=*/true);
    const Eigen::Matrix<double, 3, Eigen::Dynamic> aligned =
        (T.topLeftCorner<3, 3>() * src).colwise() + T.topRightCorner<3, 1>();
    const double expected = (aligned - dst).colwise().norm().mean();
    EXPECT_NEAR(ours[f].item<double>(), expected, 1e-6) << "frame " << f;
  }
}

TEST(Metrics, ScaledCopyHasZeroNMpjpe) {
  const int64_t n = 12;
  const auto gt = random_poses(n, 7);
  const auto scale = torch::linspace(0.7, 1.4, n, torch::kFloat64).view({n, 1, 1});
  const auto pred = gt * scale;  // a different scale in every frame
  EXPECT_LT(n_mpjpe_per_frame(pred, gt).abs().max().item<double>(), 1e-9);
  EXPECT_GT(mpjpe(pred, gt).item<double>(), 10.0);
}

TEST(Metrics, NMpjpeOfAKnownScaleFit) {
  // One joint at (1,0,0), target (2,0,0) and (0,1,0): s = 2 / 1 after pooling both joints.
  const auto pred = torch::tensor({1.0, 0.0, 0.0, 0.0, 0.0, 0.0}, torch::kFloat64).view({1, 2, 3});
  const auto gt = torch::tensor({2.0, 0.0, 0.0, 0.0, 1.0, 0.0}, torch::kFloat64).view({1, 2, 3});
  // Scaled pred = (2,0,0), (0,0,0): errors 0 and 1, mean 0.5.
  EXPECT_NEAR(n_mpjpe(pred, gt).item<double>(), 0.5, 1e-12);
}

TEST(Metrics, KnownVelocityErrors) {
  const int64_t T = 6;
  torch::manual_seed(8);
  const auto gt = torch::randn({T, 4, 3}, torch::kFloat64) * 100.0;
  // A drift of (3, 4, 0) mm per frame: every velocity is off by 5 mm.
  const auto frame = torch::arange(T, torch::kFloat64).view({T, 1, 1});
  const auto drift = gt + frame * torch::tensor({3.0, 4.0, 0.0}, torch::kFloat64);
  EXPECT_NEAR(velocity_error(drift, gt).item<double>(), 5.0, 1e-9);
  // One joint displaced by 12 mm in one frame: the two differences touching that frame
  // are off by 12 mm on 1 of 4 joints -> 3 mm; the others 0.
  auto spike = gt.clone();
  spike[2][0][0] += 12.0;
  const auto per_frame = velocity_error_per_frame(spike, gt);
  ASSERT_EQ(per_frame.sizes(), torch::IntArrayRef({T - 1}));
  EXPECT_TRUE(torch::allclose(per_frame, torch::tensor({0.0, 3.0, 3.0, 0.0, 0.0}, torch::kFloat64),
                              0.0, 1e-9));
  // A single frame has no velocities.
  EXPECT_EQ(velocity_error_per_frame(gt.narrow(0, 0, 1), gt.narrow(0, 0, 1)).numel(), 0);
}

TEST(Metrics, BatchedPerFrameMatchesFrameByFrame) {
  torch::manual_seed(9);
  const auto gt = torch::randn({2, 5, kJ, 3}, torch::kFloat64);
  const auto pred = gt + torch::randn({2, 5, kJ, 3}, torch::kFloat64) * 0.1;
  const auto p = p_mpjpe_per_frame(pred, gt);
  const auto nn = n_mpjpe_per_frame(pred, gt);
  const auto v = velocity_error_per_frame(pred, gt);
  ASSERT_EQ(p.sizes(), torch::IntArrayRef({2, 5}));
  ASSERT_EQ(v.sizes(), torch::IntArrayRef({2, 4}));
  for (int64_t b = 0; b < 2; ++b) {
    EXPECT_TRUE(torch::allclose(v[b], velocity_error_per_frame(pred[b], gt[b])));
    for (int64_t t = 0; t < 5; ++t) {
      EXPECT_NEAR(p[b][t].item<double>(), p_mpjpe(pred[b][t], gt[b][t]).item<double>(), 1e-12);
      EXPECT_NEAR(nn[b][t].item<double>(), n_mpjpe(pred[b][t], gt[b][t]).item<double>(), 1e-12);
    }
  }
}

TEST(Metrics, EntryChecksRejectBadShapes) {
  const auto a = torch::zeros({4, kJ, 3});
  EXPECT_THROW(mpjpe(a, torch::zeros({4, kJ - 1, 3})), c10::Error);
  EXPECT_THROW(p_mpjpe(torch::zeros({4, kJ, 2}), torch::zeros({4, kJ, 2})), c10::Error);
  EXPECT_THROW(n_mpjpe(a, a.to(torch::kFloat64)), c10::Error);
  EXPECT_THROW(velocity_error(torch::zeros({kJ, 3}), torch::zeros({kJ, 3})), c10::Error);
  EXPECT_THROW(velocity_error(torch::zeros({1, kJ, 3}), torch::zeros({1, kJ, 3})), c10::Error);
}

}  // namespace
}  // namespace liftkit::eval
