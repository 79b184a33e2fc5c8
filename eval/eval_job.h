// `liftkit eval` as a library call: evaluate a checkpoint on a dataset, print the per-action
// table, refuse non-finite metrics, then write each requested output (predictions file,
// JSON report) on its own, naming any that could not be written.
#pragma once

#include <ostream>
#include <string>

#include "eval/evaluate.h"

namespace liftkit::eval {

struct EvalJob {
  std::string checkpoint;  // training checkpoint (.pt)
  std::string data;        // liftkit-pose HDF5 dataset
  std::string json;        // "" = no JSON report
  EvalOptions options;     // subjects, actions, TTA, precision, metrics, save_predictions, ...
};

// Writes the table to `out` and a line per written file (or per failed write and
// non-finite metric) to `err`. Throws liftkit::Error when a metric is not finite (nothing
// written then) or when an output could not be written (the others are).
void run_eval_job(const EvalJob& job, std::ostream& out, std::ostream& err);

}  // namespace liftkit::eval
