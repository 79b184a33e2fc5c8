// Training-step throughput (`liftkit bench train`): times whole steps (sampler + forward +
// backward + Adam) and each phase, after a warm-up, on a config's model and data; with
// train.precision = "bf16", bf16 against fp32 in one run.
#pragma once

#include <cstdint>
#include <optional>
#include <ostream>
#include <string>

#include <torch/torch.h>

#include "data/dataset.h"
#include "train/config.h"

namespace liftkit::train {

struct BenchTrainOptions {
  int64_t batches = 20;  // timed steps
  int64_t warmup = 3;    // untimed steps first (allocator, OpenBLAS buffers)
  torch::Device device = torch::kCPU;
  // When set: LibTorch's profiler records the timed steps (each in a "fp32 step" or
  // "bf16 step" scope) and writes a Chrome trace (chrome://tracing, Perfetto) here. The
  // profiler's own cost per op is in the printed timings then.
  std::string profile;
};

// One precision's figures.
struct BenchTrainResult {
  std::string precision = "fp32";   // train.precision of these steps
  int64_t batch_size = 0;           // output frames per step
  double samples_per_s = 0;         // median over timed steps
  double step_ms = 0;               // median step time
  double sampler_ms = 0, forward_ms = 0, backward_ms = 0, optimizer_ms = 0;  // medians
  double unlabeled_terms_ms = 0;    // semi-supervised: forward of the projection + bone terms (median)
  double gflop_per_s = 0;           // 3 x training_flops_per_frame x samples/s (pose model)
  double peak_rss_mib = 0;          // VmHWM of this process
  double peak_tensor_mib = 0;       // models::cpu_tensor_memory()'s peak (0 if not counted)
};

// With train.precision = "bf16", fp32 and bf16 side by side: two identically initialised
// models take the same batches, their timed steps interleaved (order alternating) so that
// background load affects both alike.
struct BenchTrainReport {
  BenchTrainResult result;                // the config's precision
  std::optional<BenchTrainResult> fp32;   // bf16 runs only: the fp32 steps beside it
  double speedup = 1;                     // result.samples_per_s / fp32->samples_per_s
  // Minor page faults of the process per timed step (every lane's): memory the allocator
  // mapped afresh instead of reusing; ~0 when freed blocks are kept for the next step.
  double page_faults_per_step = 0;
  // Semi-supervised configs (data.subjects_unlabeled): result is the semi-supervised step;
  // beside it, interleaved on the same batches, the supervised step (pose only, and pose +
  // trajectory) and the semi-supervised step without its projection and bone-length terms.
  std::optional<BenchTrainResult> supervised, supervised_trajectory, without_terms;
};

// Semi-supervised configs: see BenchTrainReport::supervised. Runs the benchmark and prints a small report to `out`.
BenchTrainReport bench_train(const RunConfig& config, const data::Dataset& dataset,
                             const std::string& source, const BenchTrainOptions& options,
                             std::ostream& out);

}  // namespace liftkit::train
