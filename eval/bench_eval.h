// Throughput and memory of whole-sequence evaluation with the Dense model. Backs
// `liftkit bench eval`.
#pragma once

#include <cstdint>
#include <optional>
#include <ostream>
#include <string>

#include "models/model.h"
#include "models/precision.h"

namespace liftkit::eval {

struct BenchEvalOptions {
  int64_t frames = 10000;         // timed sequence length
  int64_t long_frames = 100000;   // one untimed pass to measure peak memory; 0 skips it
  int repeats = 5;                // the median repeat is reported
  int64_t window_frames = 4096;   // as EvalOptions::window_frames
  uint64_t seed = 1;              // weights and the random input sequence
  // bf16: fp32 and bf16 side by side (the same model and input, timed runs interleaved).
  models::Precision precision = models::Precision::kFp32;
  torch::Device device = torch::kCPU;  // where the model and the windows run
  // When set: after the timed runs, one more windowed forward of the timed sequence runs
  // under LibTorch's profiler (its op trace, Chrome JSON, written here atomically).
  std::string profile;
};

// One precision's timings.
struct BenchEvalTimes {
  double forward_fps = 0, evaluate_fps = 0;  // output frames/s
  double forward_gflops = 0, evaluate_gflops = 0;
};

struct BenchEvalResult {
  double forward_fps = 0;     // output frames/s of the windowed Dense forward alone
  double evaluate_fps = 0;    // output frames/s of evaluate() (forward + all four metrics)
  double forward_gflops = 0;  // models::dense_flops_per_frame x forward_fps / 1e9
  double evaluate_gflops = 0;
  double peak_rss_mb = 0;       // VmHWM while evaluating `frames` frames
  double long_peak_rss_mb = 0;  // VmHWM while evaluating `long_frames` frames (0 if skipped)
  bool peak_reset = false;      // whether VmHWM could be reset between the two (else cumulative)
  // bf16 runs only: the fp32 figures beside them, bf16 / fp32 forward frames/s, and the
  // mean distance between the bf16 and fp32 predictions of the timed sequence (mm, taking
  // the model's output unit as metres).
  std::optional<BenchEvalTimes> fp32;
  double forward_speedup = 1, evaluate_speedup = 1;
  double bf16_fp32_difference_mm = 0;
};

// Builds a freshly initialised Dense model of `cfg` (seeded) in eval mode on options.device and a
// random sequence of `frames` normalised 2D poses with random 3D targets; after one
// untimed warm-up of each, times `repeats` alternating runs of (a) the windowed forward and
// (b) evaluate() with TTA off, and writes a summary to `out`: frames/s, GFLOP/s, and peak
// resident memory (VmHWM from /proc/self/status) for `frames` and `long_frames` frames.
// With options.precision = bf16 each timed repeat runs all four (fp32 and bf16 forward and
// evaluate) and the fp32 figures are reported beside the bf16 ones (the result's main
// figures are bf16's; the memory passes run in bf16).
// Throws liftkit::UsageError for bad options.
BenchEvalResult bench_eval(const models::ModelConfig& cfg, const BenchEvalOptions& options,
                           std::ostream& out);

}  // namespace liftkit::eval
