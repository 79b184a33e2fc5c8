// The recipe's schedules: known values at the ends and in between.
#include <gtest/gtest.h>

#include <cmath>

#include "train/schedule.h"

namespace liftkit::train {
namespace {

TEST(Schedule, BatchNormMomentumDecaysFromStartToEnd) {
  TrainConfig c;  // 60 epochs, 0.1 -> 0.001
  EXPECT_DOUBLE_EQ(bn_momentum_at_epoch(c, 0), 0.1);
  EXPECT_NEAR(bn_momentum_at_epoch(c, 60), 0.001, 1e-15);
  EXPECT_NEAR(bn_momentum_at_epoch(c, 30), 0.01, 1e-15);  // geometric midpoint
  // VideoPose3D's formula, written out: 0.1 * exp(-e / epochs * ln(0.1 / 0.001)).
  EXPECT_NEAR(bn_momentum_at_epoch(c, 7), 0.1 * std::exp(-7.0 / 60.0 * std::log(100.0)), 1e-15);
  for (int64_t e = 1; e <= 60; ++e) EXPECT_LT(bn_momentum_at_epoch(c, e), bn_momentum_at_epoch(c, e - 1));
  c.epochs = 4;
  c.bn_momentum_start = 0.2;
  c.bn_momentum_end = 0.0125;
  EXPECT_NEAR(bn_momentum_at_epoch(c, 1), 0.1, 1e-15);  // ratio 16 over 4 epochs: halves each
  EXPECT_NEAR(bn_momentum_at_epoch(c, 4), 0.0125, 1e-15);
}

TEST(Schedule, LearningRateDecaysGeometrically) {
  TrainConfig c;  // 1e-3, x0.95 per epoch
  EXPECT_DOUBLE_EQ(lr_at_epoch(c, 0), 1e-3);
  EXPECT_DOUBLE_EQ(lr_at_epoch(c, 1), 0.95e-3);
  EXPECT_NEAR(lr_at_epoch(c, 2), 0.9025e-3, 1e-18);
  EXPECT_NEAR(lr_at_epoch(c, 59), 1e-3 * std::pow(0.95, 59), 1e-18);
  c.lr_decay = 1.0;
  EXPECT_DOUBLE_EQ(lr_at_epoch(c, 40), 1e-3);
}

}  // namespace
}  // namespace liftkit::train
