// Learning-rate and BatchNorm-momentum schedules (see schedule.h).
#include "train/schedule.h"

#include <cmath>

#include "core/error.h"

namespace liftkit::train {

double lr_at_epoch(const TrainConfig& cfg, int64_t epoch) {
  LIFTKIT_ASSERT(epoch >= 0, "epoch is 0-based");
  return cfg.lr * std::pow(cfg.lr_decay, static_cast<double>(epoch));
}

double bn_momentum_at_epoch(const TrainConfig& cfg, int64_t epoch) {
  LIFTKIT_ASSERT(epoch >= 0 && cfg.epochs >= 1, "epoch is 0-based, epochs >= 1");
  const double ratio = cfg.bn_momentum_start / cfg.bn_momentum_end;
  return cfg.bn_momentum_start *
         std::exp(-static_cast<double>(epoch) / static_cast<double>(cfg.epochs) * std::log(ratio));
}

}  // namespace liftkit::train
