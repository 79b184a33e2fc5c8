// An experiment's outputs: each run's evaluation (read back from its eval.json) and training
// history, as the published-layout markdown tables, results.csv, results.json and loss.svg.
// Torch-free.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "eval/report.h"

namespace liftkit::experiments {

struct GroupResult {
  std::string group;    // full action-group name, e.g. "WalkDog"
  int64_t frames = 0;   // evaluated output frames
  eval::Errors errors;  // mm; NaN where eval.json has null
};

// One evaluated sequence (a camera of a take), from eval.json's "sequences".
struct SequenceResult {
  std::string subject, action, camera;
  std::string group;    // data::action_group(action)
  int64_t frames = 0;
  eval::Errors errors;  // mm; NaN where eval.json has null
};

struct RunResult {
  std::string name, label, config_path;  // as in the plan (experiments/plan.h)
  std::vector<std::pair<std::string, std::string>> sweep;  // a sweep's row: "table.key" -> TOML value
  bool seeded = false;                   // one seed of a row (a plan with seeds)
  uint64_t seed = 0;                     // its train.seed
  // From eval.json (eval::to_json).
  std::string model;
  int64_t parameters = 0;
  int64_t receptive_field = 0;
  bool tta = true;
  std::vector<GroupResult> groups;  // in eval.json's order (eval::EvalReport::group_order)
  eval::Errors average;             // the headline "Avg": unweighted mean over groups
  std::vector<SequenceResult> sequences;  // empty for an eval.json written before they were kept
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
  std::vector<RunResult> runs;             // in the plan's order; with seeds, each row's seeds in turn
  std::vector<uint64_t> seeds;             // the plan's seeds (empty: one run per row)
  std::string baseline;                    // the plan's baseline row, or ""
};

// A table row: the runs of one plan row (one per seed, or the one run).
struct RowRuns {
  std::string name, label;
  std::vector<const RunResult*> runs;
};
std::vector<RowRuns> rows_of(const ExperimentResults& results);

// Fills the eval.json part of `run` from the file at `path` (written by eval::write_json);
// throws liftkit::Error naming the file when it cannot be read or lacks a key.
void read_eval_json(const std::string& path, RunResult& run);

// Fills the eval.json part of `run` from a report (what read_eval_json reads back from its
// JSON form, without the rounding to text).
void fill_from_report(const eval::EvalReport& report, RunResult& run);

// A markdown table cell that shows `s` as it is: '|' and markdown's inline syntax (\ ` * _
// [ ] < >) backslash-escaped, & < > as character references (renderers pass HTML through).
std::string md_cell(const std::string& s);

// The median of `values` (mean of the middle two for an even count; 0 when empty).
double median(std::vector<double> values);

// A markdown table in the layout papers publish: a caption line, then "| Method | Dir. |
// Disc. | ... | WalkT. | Avg | Parameters |" (the 15 Human3.6M groups in their usual
// order) and one row per run: its label, the group means of `metric` in mm to one decimal
// ("-" for a group the data lacks or a value not computed), Avg (the report's average) and
// the parameter count in millions to two decimals ("8.56M"; below 10,000 the exact count).
// With seeds, one row per plan row: each cell the mean over its seeds and, with two or
// more, "± s" (the sample standard deviation), and a "Seeds" column before "Parameters".
// `metric_name` is the caption's name for it, e.g. "MPJPE (Protocol #1)".
std::string markdown_table(const ExperimentResults& results, double eval::Errors::*metric,
                           const std::string& metric_name);

// One row per (run, group) and one "Avg" row per run: run, label, group, frames, mpjpe_mm,
// p_mpjpe_mm, n_mpjpe_mm, mpjve_mm, parameters, epochs, train_seconds, samples_per_s. Values
// are written exactly (shortest round-trip form); not computed is an empty cell.
std::string results_csv(const ExperimentResults& results);

// {"description", "plan", "subjects_test", "epochs", "runs": [{"name", "label", ("seed",
// "sweep": {key: value},) "config", "train_seconds", "samples_per_s", then eval.json's keys: "model", "parameters",
// "receptive_field", "tta", "actions": {group: {"frames", "mpjpe", "p_mpjpe", "n_mpjpe",
// "mpjve"}}, "average": {...}, "train_mm": [per epoch], "val_mm": [...]}]}; values not
// computed are null. With seeds also "seeds" and "summary"; with a baseline "baseline" and
// "compare" (experiments/compare.h compare_json).
std::string results_json(const ExperimentResults& results);

// Writes mpjpe.md, p_mpjpe.md, results.csv, results.json, loss.svg (every run's training
// and validation curves overlaid; with seeds, each row's mean over its seeds in a min..max
// band), report.html (experiments/report.h) and, with a baseline, compare.md into `dir`,
// each atomically.
void write_results(const ExperimentResults& results, const std::string& dir);

}  // namespace liftkit::experiments
