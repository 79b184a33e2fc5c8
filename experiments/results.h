// An experiment's outputs: each run's evaluation (read back from its eval.json) and training
// history, as the published-layout markdown tables, results.csv, results.json and loss.svg.
// Torch-free.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "eval/report.h"

namespace liftkit::experiments {

struct GroupResult {
  std::string group;    // full action-group name, e.g. "WalkDog"
  int64_t frames = 0;   // evaluated output frames
  eval::Errors errors;  // mm; NaN where eval.json has null
};

struct RunResult {
  std::string name, label, config_path;  // as in the plan (experiments/plan.h)
  // From eval.json (eval::to_json).
  std::string model;
  int64_t parameters = 0;
  int64_t receptive_field = 0;
  bool tta = true;
  std::vector<GroupResult> groups;  // in eval.json's order (eval::EvalReport::group_order)
  eval::Errors average;             // the headline "Avg": unweighted mean over groups
  // From the run's training history (train/checkpoint.h TrainingState::history).
  std::vector<double> train_mm, val_mm;  // per epoch
  double train_seconds = 0;              // sum of the epochs' seconds
  double samples_per_s = 0;              // median of the epochs' samples_per_s

  const GroupResult* find(const std::string& group) const;
};

struct ExperimentResults {
  std::string description;                 // the plan's, shown above each table
  std::string plan_path;
  std::vector<std::string> subjects_test;  // what every run was evaluated on
  int64_t epochs = 0;                      // what every run was trained for
  std::vector<RunResult> runs;             // table rows, in the plan's order
};

// Fills the eval.json part of `run` from the file at `path` (written by eval::write_json);
// throws liftkit::Error naming the file when it cannot be read or lacks a key.
void read_eval_json(const std::string& path, RunResult& run);

// The median of `values` (mean of the middle two for an even count; 0 when empty).
double median(std::vector<double> values);

// A markdown table in the layout papers publish: a caption line, then "| Method | Dir. |
// Disc. | ... | WalkT. | Avg | Parameters |" (the 15 Human3.6M groups in their usual
// order) and one row per run: its label, the group means of `metric` in mm to one decimal
// ("-" for a group the data lacks or a value not computed), Avg (the report's average) and
// the parameter count in millions to two decimals ("8.56M"; below 10,000 the exact count).
// `metric_name` is the caption's name for it, e.g. "MPJPE (Protocol #1)".
std::string markdown_table(const ExperimentResults& results, double eval::Errors::*metric,
                           const std::string& metric_name);

// One row per (run, group) and one "Avg" row per run: run, label, group, frames, mpjpe_mm,
// p_mpjpe_mm, n_mpjpe_mm, mpjve_mm, parameters, epochs, train_seconds, samples_per_s. Values
// are written exactly (shortest round-trip form); not computed is an empty cell.
std::string results_csv(const ExperimentResults& results);

// {"description", "plan", "subjects_test", "epochs", "runs": [{"name", "label", "config",
// "train_seconds", "samples_per_s", then eval.json's keys: "model", "parameters",
// "receptive_field", "tta", "actions": {group: {"frames", "mpjpe", "p_mpjpe", "n_mpjpe",
// "mpjve"}}, "average": {...}}]}; values not computed are null.
std::string results_json(const ExperimentResults& results);

// Writes mpjpe.md, p_mpjpe.md, results.csv, results.json and loss.svg (every run's training
// and validation curves overlaid) into `dir`, each atomically.
void write_results(const ExperimentResults& results, const std::string& dir);

}  // namespace liftkit::experiments
