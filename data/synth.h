// Procedural, Human3.6M-format training data: real cameras, per-subject bone lengths,
// per-action motion, projected 2D with optional detector-like noise.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

struct SynthOptions {
  std::vector<std::string> subjects;  // empty: all 7 Human3.6M subjects
  int64_t frames = 600;               // frames per action sequence
  uint64_t seed = 1;
  double noise_px = 0.0;              // std of 2D pixel jitter; > 0 also adds rare outliers
  double fps = 50.0;
};

// Deterministic for given options: the same options give bit-identical datasets.
Dataset synthesize(const SynthOptions& options);

}  // namespace liftkit::data
