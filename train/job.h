// `liftkit train` as a library call: which config (a file, a shipped name, or a run's own
// for --resume), which run directory, a --nproc launch or one rank of a data-parallel job
// (the torchrun environment), the training itself and the closing lines. The CLI only
// parses arguments into JobOptions and returns run_job's exit code.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "train/config.h"

namespace liftkit::train {

struct JobOptions {
  std::string config;              // TOML file or shipped name (e.g. "smoke"); empty with resume
  std::vector<std::string> sets;   // "table.key=value" overrides, applied in order
  std::string data;                // liftkit-pose file replacing data.path; "" keeps the config's
  std::string out;                 // run directory; "" = runs/<config>-<YYYYmmdd-HHMMSS>
  std::string resume;              // continue the run in this directory from its last.pt
  bool allow_changes = false;      // with resume: accept changed data/recipe keys (trainer.h)
  std::string device = "cpu";      // cpu, cuda or cuda:N (a rank's cuda is cuda:LOCAL_RANK)
  int64_t stop_after = -1;         // >= 0: return once this many epochs of the schedule are done
  int nproc = 1;                   // > 1: launch that many local ranks and watch them
  int dist_timeout_s = 300;        // a collective waiting longer fails
  std::string dist_backend;        // "gloo", "nccl" or "" (from the device)
};

// A config path (or a bare shipped name) with `sets` applied, and `data_path` (when given)
// recorded as data.path, so the config saved with a run names the data actually used.
// `resolved_path` (optional) receives the config file's path.
RunConfig load_named_config(const std::string& config, const std::vector<std::string>& sets,
                            const std::string& data_path, std::string* resolved_path = nullptr);

// --nproc's bound: ranks beyond a few per core only contend for the same cores.
inline constexpr int kRanksPerCore = 4;

// Runs the job and returns the process's exit code: 0 when training ended (all epochs, or
// stop_after); 128 + signal when SIGINT/SIGTERM stopped it (rank 0 then says how to
// continue); with nproc > 1, the launcher's code (launcher.h). Rank 0 writes the training
// log, the run directory line and the resume hint to `out`; the launcher writes to `err`.
// Throws liftkit::UsageError for bad options (resume with config or out, allow_changes
// without resume, nproc beyond kRanksPerCore per core or beyond train.batch_size, ...)
// and liftkit::Error for bad data or files.
int run_job(const JobOptions& options, std::ostream& out, std::ostream& err);

}  // namespace liftkit::train
