// `liftkit import videopose3d`: a checkpoint written by VideoPose3D's run.py (a torch.save
// dict whose 'model_pos' is the TemporalModel state dict; legacy or zip serialisation) to a
// liftkit checkpoint that eval, export and infer use like any other. Debian's python3-torch
// reads the pickle (train/videopose3d_checkpoint.py, embedded in the binary); C++ checks
// the tensors against the architecture their shapes imply and writes the checkpoint.
#pragma once

#include <string>

#include "models/options.h"

namespace liftkit::train {

// Returns the imported model's config (videopose3d, widths/channels/joints from the
// shapes, `causal` as given: the weights do not record it, Human3.6M's 17-joint layout).
// A semi-supervised checkpoint's 'model_traj' becomes the checkpoint's trajectory model
// (train/checkpoint.h). Throws liftkit::Error naming `bin_path` when the file is not such a
// checkpoint; writes `out_path` atomically.
models::ModelConfig import_videopose3d(const std::string& bin_path, const std::string& out_path, bool causal);

}  // namespace liftkit::train
