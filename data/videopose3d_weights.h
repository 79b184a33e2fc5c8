// The intermediate file of `liftkit import videopose3d`: a VideoPose3D run.py checkpoint's
// TemporalModel weights as export/videopose3d_checkpoint.py writes them (HDF5: attributes
// format = "liftkit-videopose3d-weights", version 1, filter_widths, channels, joints_in,
// joints_out, epoch, source, serialisation; datasets /weights/<state-dict key>; with a
// trajectory model, a group /trajectory holding the same attributes and weights).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/array.h"

namespace liftkit::data {

struct VideoPose3DWeights {
  std::vector<int64_t> filter_widths;
  int64_t channels = 0, joints_in = 0, joints_out = 0;
  int64_t epoch = -1;         // run.py's epoch, -1 when absent
  std::string source;         // the .bin it came from
  std::string serialisation;  // "legacy" | "zip"
  std::map<std::string, FloatArray> weights;  // state-dict key -> tensor
  // A semi-supervised checkpoint's 'model_traj' (group /trajectory with the same attributes
  // and weights; empty weights when absent).
  struct Trajectory {
    std::vector<int64_t> filter_widths;
    int64_t channels = 0, joints_in = 0, joints_out = 0;
    std::map<std::string, FloatArray> weights;
  } trajectory;
};

// Throws liftkit::Error naming the file and HDF5 path when it is not such a file.
VideoPose3DWeights read_videopose3d_weights(const std::string& path);

}  // namespace liftkit::data
