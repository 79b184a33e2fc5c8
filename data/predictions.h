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
  FloatArray targets_3d;             // [C, T, J, 3] same frame and units; empty when unknown
                                     // (liftkit infer: no ground truth)
  // With a trajectory model: the predicted root position [C, T, 1, 3] (camera frame,
  // metres; add it to predictions_3d for absolute positions) and the true one (empty when unknown).
  FloatArray root_3d;
  FloatArray target_root_3d;
};

struct Predictions {
  double fps = 50.0;
  Skeleton skeleton;
  std::vector<PredictionRecord> records;  // file order: subjects, then actions, by name
};

// Root attributes as liftkit-pose (format = "liftkit-pose-predictions", version, layout,
// fps), /skeleton as in the dataset, then /subjects/<s>/actions/<a>/{predictions_3d,
// targets_3d, root_3d, target_root_3d (the last three when known)} with a `cameras` attribute. Written to a temp file, then renamed.
void write_predictions(const std::string& path, const Skeleton& skeleton, double fps,
                       const std::vector<PredictionRecord>& records);

// Reads a file write_predictions wrote; throws liftkit::Error naming the file and HDF5 path.
Predictions read_predictions(const std::string& path);

// The root attribute 'format' of an HDF5 file ("liftkit-pose", "liftkit-pose-predictions",
// ...); throws liftkit::Error naming the file when it is not HDF5 or has none.
std::string hdf5_format(const std::string& path);

}  // namespace liftkit::data
