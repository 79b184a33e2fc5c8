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
};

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
