// Writer for evaluation predictions: a liftkit-pose-style HDF5 file that lets anyone
// recompute the metrics independently (see docs/data-format.md, "Predictions").
#pragma once

#include <string>
#include <vector>

#include "data/array.h"
#include "data/dataset.h"

namespace liftkit::data {

struct PredictionRecord {
  std::string subject, action;       // e.g. "S9", "Walking 1"
  std::vector<std::string> cameras;  // order of the first axis below
  FloatArray predictions_3d;         // [C, T, J, 3] camera frame, root-relative, metres
  FloatArray targets_3d;             // [C, T, J, 3] same frame and units
};

// Root attributes as liftkit-pose (format = "liftkit-pose-predictions", version, layout,
// fps), /skeleton as in the dataset, then /subjects/<s>/actions/<a>/{predictions_3d,
// targets_3d} with a `cameras` attribute. Written to a temp file, then renamed.
void write_predictions(const std::string& path, const Skeleton& skeleton, double fps,
                       const std::vector<PredictionRecord>& records);

}  // namespace liftkit::data
