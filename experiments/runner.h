// Runs a plan (experiments/plan.h): trains and evaluates each run in its own directory,
// continuing where an earlier invocation stopped, then writes the tables (results.h).
#pragma once

#include <ostream>
#include <string>

#include "experiments/plan.h"
#include "experiments/results.h"
#include "train/progress.h"

namespace liftkit::experiments {

struct RunnerOptions {
  std::string out_dir;     // DIR: DIR/<run>/ per run, the tables in DIR itself
  std::string device = "cpu";  // "cpu", "cuda" or "cuda:N", for training and evaluation
  train::ProgressBar::Mode progress = train::ProgressBar::Mode::Auto;
  // --shard I/N: only the runs whose index (plan_jobs order) modulo N is I, and no tables
  // (another shard may be writing its runs; `experiment report` or an unsharded run writes
  // them). Runs of different shards never share a directory.
  int shard_index = 0, shard_count = 1;
  // --nproc N: each run trains data-parallel in N local ranks (`liftkit train --nproc N`, a
  // process each); evaluation stays in this process.
  int nproc = 1;
};

// Where a run stands: not started, trained partly (or trained but not evaluated), done
// (every epoch and eval.json), or trained with another config than the plan's.
enum class JobState { kNew, kPartial, kDone, kConflict };
const char* job_state_name(JobState s);  // "new", "partial", "done", "other config"
JobState job_state(const PlanJob& job, const std::string& out_dir);

// `experiment run --list`: one line per run (index, row, seed, directory, state).
void list_plan(const Plan& plan, const std::string& out_dir, std::ostream& out);

// `experiment report`: the tables from every finished run (a row with some seeds done shows
// those), the unfinished ones listed on `out`; throws liftkit::Error when none is done.
ExperimentResults report_plan(const Plan& plan, const std::string& out_dir, std::ostream& out);

// For each run, in DIR/<name>:
// - no last.pt: trains from scratch (train::train), then evaluates;
// - last.pt with fewer epochs done than the config asks for: resumes training, then
//   evaluates;
// - last.pt with every epoch done but no eval.json: only evaluates;
// - both: nothing (the run is up to date).
// Evaluation scores best.pt on data.subjects_test (and data.actions) with test-time flip
// augmentation and writes eval.json. The dataset is loaded once, and only when some run
// needs it. Then writes DIR/mpjpe.md, p_mpjpe.md, results.csv, results.json and loss.svg.
// Progress and each run's table go to `out`.
//
// A run directory whose last.pt was trained with another config (any key but
// train.epochs), or with more epochs than the config asks for, is a liftkit::UsageError
// naming the keys: its results would not be the plan's. Data and file errors throw
// liftkit::Error.
ExperimentResults run_plan(const Plan& plan, const RunnerOptions& options, std::ostream& out);

}  // namespace liftkit::experiments
