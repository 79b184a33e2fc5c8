// Per-epoch hyper-parameter schedules of the VideoPose3D recipe, as pure functions of the
// epoch so that a resumed run computes exactly the values an uninterrupted one does.
#pragma once

#include <cstdint>

#include "train/config.h"

namespace liftkit::train {

// Learning rate while training epoch `epoch` (0-based): lr * lr_decay^epoch.
double lr_at_epoch(const TrainConfig& cfg, int64_t epoch);

// BatchNorm momentum while training epoch `epoch` (0-based): decays exponentially from
// bn_momentum_start at epoch 0 to bn_momentum_end at epoch == epochs, i.e.
// start * exp(-epoch / epochs * ln(start / end)); 0.1 -> 0.001 by default.
double bn_momentum_at_epoch(const TrainConfig& cfg, int64_t epoch);

}  // namespace liftkit::train
