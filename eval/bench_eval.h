// Throughput and memory of whole-sequence evaluation with the Dense model. Backs
// `liftkit bench eval`.
#pragma once

#include <cstdint>
#include <ostream>

#include "models/model.h"

namespace liftkit::eval {

struct BenchEvalOptions {
  int64_t frames = 10000;         // timed sequence length
  int64_t long_frames = 100000;   // one untimed pass to measure peak memory; 0 skips it
  int repeats = 5;                // the median repeat is reported
  int64_t window_frames = 4096;   // as EvalOptions::window_frames
  uint64_t seed = 1;              // weights and the random input sequence
};

struct BenchEvalResult {
  double forward_fps = 0;     // output frames/s of the windowed Dense forward alone
  double evaluate_fps = 0;    // output frames/s of evaluate() (forward + all four metrics)
  double forward_gflops = 0;  // models::dense_flops_per_frame x forward_fps / 1e9
  double evaluate_gflops = 0;
  double peak_rss_mb = 0;       // VmHWM while evaluating `frames` frames
  double long_peak_rss_mb = 0;  // VmHWM while evaluating `long_frames` frames (0 if skipped)
  bool peak_reset = false;      // whether VmHWM could be reset between the two (else cumulative)
};

// Builds a freshly initialised Dense model of `cfg` (seeded) in eval mode on the CPU and a
// random sequence of `frames` normalised 2D poses with random 3D targets; after one
// untimed warm-up of each, times `repeats` alternating runs of (a) the windowed forward and
// (b) evaluate() with TTA off, and writes a summary to `out`: frames/s, GFLOP/s, and peak
// resident memory (VmHWM from /proc/self/status) for `frames` and `long_frames` frames.
// Throws liftkit::UsageError for bad options.
BenchEvalResult bench_eval(const models::ModelConfig& cfg, const BenchEvalOptions& options,
                           std::ostream& out);

}  // namespace liftkit::eval
