// Training checkpoints: everything needed to continue a run bit-identically (weights,
// Adam state, epoch, sampler RNG, resolved config, per-epoch history), written atomically.
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "models/model.h"

namespace liftkit::train {

// One row of metrics.csv.
struct EpochMetrics {
  int64_t epoch = 0;               // 1-based
  double train_mpjpe_mm = 0;       // mean training loss over the epoch (dropout on)
  double val_mpjpe_mm = 0;         // MPJPE on the test subjects, Dense variant, no flips
  double lr = 0;                   // learning rate used in this epoch
  double bn_momentum = 0;          // BatchNorm momentum used in this epoch
  double seconds = 0;              // wall time of training + validation
  double samples_per_s = 0;        // training samples (output frames) per second
  // With a trajectory model (NaN without, and for terms an epoch did not have):
  double train_trajectory = std::nan("");   // mean 1/depth-weighted root error (the trajectory loss)
  double val_trajectory_mm = std::nan("");  // mean root position error on the test subjects, mm
  double train_projection = std::nan("");   // mean 2D reprojection error of the unlabelled half, normalised screen units
  double train_bone_m = std::nan("");       // mean bone-length penalty, metres
  bool has_trajectory() const { return !std::isnan(train_trajectory) || !std::isnan(val_trajectory_mm); }
};

// Facts about a run that are not config keys, recorded in every checkpoint and compared
// when it resumes (train/resume.h). Checkpoints from before they had keys of their own
// carried them as "# run: key = value" lines of the saved config; those read back too.
struct RunFacts {
  int64_t intra_op_threads = 0;  // LibTorch's intra-op threads of the run; 0: not recorded
  int64_t processes = 0;         // data-parallel ranks; 0: not recorded (then 1)
  std::string data_fingerprint;  // "synthetic", or the data file's size and first-MiB hash; "": not recorded
  bool recorded() const { return intra_op_threads > 0; }
};

struct TrainingState {
  int64_t epochs_done = 0;          // completed epochs; the next one is epochs_done (0-based)
  double lr = 0;                    // of the next epoch
  double bn_momentum = 0;           // of the next epoch
  std::string sampler_rng;          // data::ChunkSampler::rng_state() after the last epoch
  std::string config_toml;          // the resolved config (train/config.h)
  RunFacts facts;                   // of the process that wrote the checkpoint
  std::vector<EpochMetrics> history;  // one row per completed epoch
  // Set when SIGINT/SIGTERM stopped training inside epoch `epochs_done` (0-based): the
  // weights and Adam state are those after its first `steps_in_epoch` steps, and resuming
  // replays the sampler to that step and restores torch's generator, so the run continues
  // bit-identically. 0 at an epoch boundary (the usual case).
  int64_t steps_in_epoch = 0;
  double epoch_loss_sum_m = 0;  // sum over those steps of loss x output frames, metres
  int64_t epoch_samples = 0;    // output frames of those steps
  torch::Tensor torch_rng;      // torch's default CPU generator state (dropout masks) after them
  // Semi-supervision: the unlabelled stream's state (data::EndlessChunkStream::state()) at
  // the start of epoch `epochs_done`; empty without unlabelled subjects.
  std::string unlabeled_sampler;
  // A mid-epoch checkpoint with a trajectory model: the sums of the other terms so far
  // (trajectory x frames, projection x unlabelled frames, bone x unlabelled frames,
  // unlabelled frames); empty otherwise.
  std::vector<double> epoch_extra_sums;
};

// Writes model (models::write_model), optimizer and state to "<path>.tmp-<pid>", then
// renames it over `path`. Throws liftkit::Error naming `path`; on failure the previous
// file at `path` is untouched and no temporary file remains. A trajectory model goes
// under "trajectory/" with the same keys and checksums as the pose model's.
void write_checkpoint(const std::string& path, models::LiftingModel& model,
                      const torch::optim::Optimizer& optimizer, const TrainingState& state,
                      models::LiftingModel* trajectory = nullptr);

// Reads a checkpoint written by write_checkpoint; throws liftkit::Error naming the file
// when it is missing or not a liftkit checkpoint.
class CheckpointReader {
 public:
  // Tensors (weights, optimizer state) are loaded onto `device`.
  explicit CheckpointReader(const std::string& path, torch::Device device = torch::kCPU);
  const std::string& path() const { return path_; }
  models::ModelConfig model_config();
  TrainingState state();
  void load_model(models::LiftingModel& model);        // model built from model_config()
  bool has_trajectory();                                 // a "trajectory/" model is stored
  models::ModelConfig trajectory_config();              // throws without one
  void load_trajectory(models::LiftingModel& model);   // built from trajectory_config()
  void load_optimizer(torch::optim::Optimizer& optimizer);  // over model's parameters

 private:
  torch::serialize::InputArchive trajectory_archive();  // throws without one
  std::string path_;
  torch::serialize::InputArchive archive_;
};

}  // namespace liftkit::train
