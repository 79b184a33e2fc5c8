// The training loop of the VideoPose3D recipe: strided Training variant, Adam (AMSGrad),
// per-epoch lr and BatchNorm-momentum schedules, MPJPE loss, per-epoch validation with the
// Dense variant, crash-safe checkpoints and bit-identical resume.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "data/dataset.h"
#include "data/sampler.h"
#include "models/model.h"
#include "train/checkpoint.h"
#include "train/config.h"
#include "train/distributed.h"
#include "train/progress.h"
#include "train/step.h"

namespace liftkit::train {

struct TrainOptions {
  std::string run_dir;             // created if missing; holds checkpoints, metrics, plots
  bool resume = false;             // continue from run_dir/last.pt
  torch::Device device = torch::kCPU;
  ProgressBar::Mode progress = ProgressBar::Mode::Auto;
  int64_t stop_after_epochs = -1;  // >= 0: return once this many epochs are done (of all)
  // With resume: accept data.*, synth.* and train.* values (train.epochs and
  // train.checkpoint_every aside, which are always allowed) that differ from the run's, and
  // a data file whose fingerprint changed. Without it such a resume is refused, naming them.
  bool allow_changes = false;
  // Data-parallel training (train/distributed.h): this process is one rank of `group`
  // (not owned; nullptr: a single process). Every rank calls train() with the same config;
  // each trains on its share of every global batch; rank 0 alone writes run files and
  // `out` (the others write nothing).
  ProcessGroup* group = nullptr;
};

struct TrainResult {
  std::vector<EpochMetrics> history;  // every completed epoch, resumed ones included
  models::LiftingModel model{nullptr};  // the Training variant after the last epoch
  // SIGINT or SIGTERM when one stopped training early (see train()), else 0.
  int stop_signal = 0;
};

// Trains on `dataset` (`source` names it in messages) and writes into options.run_dir:
// config.toml, last.pt, best.pt, epoch_NNN.pt, metrics.csv and loss.svg. Writes a header
// and one summary line per epoch to `out`. With options.resume, the model hyper-parameters
// in `config` must match run_dir/last.pt's. Throws liftkit::Error for bad data or files
// (LibTorch errors are rethrown as liftkit::Error naming the run directory).
//
// Run-directory safety:
// - the directory is locked (flock on the directory itself, released when the process
//   ends, however it ends): a second train into it is refused;
// - a fresh run refuses a directory holding another run's files (best.pt, metrics.csv,
//   loss.svg, epoch_NNN.pt, or a config.toml that is not this run's);
// - "<name>.tmp-<pid>" files of processes that are no longer running are removed;
// - a resume first repairs what a kill after writing last.pt can leave behind: best.pt
//   (when last.pt's epoch is the best), epoch_NNN.pt, metrics.csv and loss.svg;
// - last.pt records the run facts (TrainingState::facts: intra-op threads, processes, the
//   data file's fingerprint); a resume with another thread or process count warns that the
//   results will not be bit-identical, other changes are refused (see allow_changes).
//
// The rooms of this job: train/run_dir.h (lock, fresh-run check, repair), train/resume.h
// (what a resume must agree on), train/data_parallel.h (the step context of a rank),
// train/stop_signals.h, and the epoch loop in trainer.cpp.
//
// SIGINT / SIGTERM while training (handlers installed for the call, the previous ones
// restored after it; a second signal kills at once): training stops after the current Adam
// step, last.pt is written as a mid-epoch checkpoint (TrainingState::steps_in_epoch) from
// which a resume continues bit-identically on the CPU, a line saying where it stopped is
// written to `out`, and the result has stop_signal set. A signal during validation or the
// epoch's file writes stops at that epoch's end instead.
//
// Fault injection for the crash-safety tests (core/fault_injection.h): with
// LIFTKIT_TEST_CRASH_AT=after_last_pt the process ends with _exit(137) (as if SIGKILLed)
// right after an epoch's last.pt is written; write:N, rename:N, link:N, fsync:N end it at a
// file-system call of the checkpoint and run-file writers.
TrainResult train(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                  const TrainOptions& options, std::ostream& out);

// What a resume repairs before it trains, for a run that needs no more training (the
// experiment runner calls it on a finished run): under the run directory's lock, removes
// the temp files of processes that are gone and re-derives from last.pt what a kill after
// writing it can leave stale (best.pt, epoch_NNN.pt, metrics.csv, loss.svg), saying so on
// `out`. Nothing to do without last.pt.
void repair_run(const std::string& run_dir, const TrainConfig& train_config, std::ostream& out);

// The dataset a config asks for: `path_override`, else config.data.path, else
// data::synthesize(config.data.synth). Sets `source` to the file name or "synthetic data".
data::Dataset load_run_data(const DataConfig& config, const std::string& path_override,
                            std::string& source);

// The config of an existing run: run_dir/last.pt's resolved config with `overrides`
// ("table.key=value") applied on top.
RunConfig resume_config(const std::string& run_dir, const std::vector<std::string>& overrides);

// The ModelConfig a run trains: config.model with the joint counts of `dataset`.
models::ModelConfig model_config_for(const RunConfig& config, const data::Dataset& dataset);

// Mean per-joint position error in mm of the Dense variant `model` (eval mode, no test-time
// flips) over every sequence of `set`, which must have 3D. With `group`, each rank
// evaluates a contiguous share of the sequences (split by frames) and the sums are
// all-reduced: every rank returns the same figure.
double validation_mpjpe_mm(models::LiftingModel& model, const data::SequenceSet& set,
                           torch::Device device, ProcessGroup* group = nullptr);

// Mean root position error in mm of the Dense trajectory model over every sequence of
// `set` (its root_3d), shared over ranks as validation_mpjpe_mm.
double validation_trajectory_mm(models::LiftingModel& trajectory, const data::SequenceSet& set,
                                torch::Device device, ProcessGroup* group = nullptr);

// Copies every parameter and buffer of `from` into `to` by name (the two variants share
// names and shapes).
void copy_weights(models::LiftingModel& from, models::LiftingModel& to);

}  // namespace liftkit::train
