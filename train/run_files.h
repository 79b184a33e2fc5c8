// The human-readable files of a run directory: metrics.csv, loss.svg, the per-epoch summary
// line, and the names of checkpoint copies (best.pt, epoch_NNN.pt; copied by core::publish_copy).
#pragma once

#include <string>
#include <vector>

#include "train/checkpoint.h"

namespace liftkit::train {

// "epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s" and one row each;
// a run with a trajectory model adds ",train_trajectory,val_trajectory_mm,train_projection_2d,
// train_bone_m" (empty fields for terms an epoch did not have: the projection and bones
// during train.warmup).
std::string metrics_csv(const std::vector<EpochMetrics>& history);

// Writes metrics.csv and loss.svg into run_dir (atomically).
void write_run_files(const std::string& run_dir, const std::vector<EpochMetrics>& history);

// "epoch   3/60  train  41.20 mm  val  48.91 mm  lr 9.03e-04  bn 0.0858  12.4 s  1352 samples/s"
// With a trajectory model: "  root 81.20 mm" (validation root error), and in semi-supervised
// epochs "  2d 0.01234  bones 3.10 mm" appended.
std::string epoch_summary(const EpochMetrics& m, int64_t epochs);

// "epoch_007.pt" for epoch 7.
std::string epoch_checkpoint_name(int64_t epoch);

}  // namespace liftkit::train
