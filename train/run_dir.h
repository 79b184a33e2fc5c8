// A training job's run directory: its lock, the fresh-run check, what a kill leaves behind
// and its repair, and the check that a last.pt belongs to the directory (trainer.h lists
// the promises). Rank 0 alone touches the directory.
#pragma once

#include <ostream>
#include <string>

#include "train/checkpoint.h"
#include "train/config.h"

namespace liftkit::train {

// An exclusive lock on the run directory for the lifetime of the object: flock on the
// directory's own descriptor, so no lock file is left behind and the kernel releases it
// when the process dies. Throws liftkit::Error when another process holds it.
class RunDirLock {
 public:
  explicit RunDirLock(const std::string& dir);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

 private:
  int fd_ = -1;
};

// A fresh run must not overwrite another run's files: refuses (UsageError) a directory
// holding best.pt, metrics.csv, loss.svg, epoch_NNN.pt or a config.toml other than
// `config_toml` (the same config.toml is what a run killed before its first epoch leaves;
// starting it again is safe).
void check_fresh_run_dir(const std::string& dir, const std::string& config_toml);

// What a kill after writing last.pt (and before the rest of the epoch's files) leaves
// stale, re-derived from last.pt's state: best.pt when last.pt's epoch is the best,
// last.pt's epoch_NNN.pt, metrics.csv and loss.svg; one line on `out` per repair.
void repair_run_files(const std::string& dir, const std::string& last_path, const TrainingState& state,
                      const TrainConfig& train_config, std::ostream& out);

// A last.pt copied in from another run would continue that run here and overwrite this
// run's best.pt and metrics.csv: its saved [model], [data] and [synth] (`saved`) must be
// those of the directory's config.toml ([train] may differ: a resume can extend the
// schedule before it writes last.pt again). Throws liftkit::Error naming the keys.
void check_checkpoint_belongs_to_run(const std::string& run_dir, const std::string& last_path,
                                     const RunConfig& saved);

}  // namespace liftkit::train
