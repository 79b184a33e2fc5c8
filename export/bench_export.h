// `liftkit bench export`: ONNX Runtime (npm's onnxruntime-node, through export/ort/run_onnx.js)
// against LibTorch on the same model, threads and inputs: a batch-1 window of R frames
// (latency) and one long sequence (frames/s).
#pragma once

#include <cstdint>
#include <ostream>
#include <string>

#include "models/model.h"

namespace liftkit::exporting {

struct BenchExportOptions {
  int64_t frames = 10000;  // the long sequence (sequence models; window models run that many windows)
  int repeats = 7;         // timed runs per case; medians are reported
  int threads = 1;         // LibTorch and ONNX Runtime intra-op threads
  uint64_t seed = 1;
  std::string runner;      // run_onnx.js; "" = $LIFTKIT_ORT_RUNNER or the source tree's export/ort
};

struct BenchExportResult {
  double torch_latency_ms = 0, ort_latency_ms = 0;  // one R-frame window, batch 1
  double torch_fps = 0, ort_fps = 0;                // output frames/s on the long sequence
  double max_abs_diff_m = 0;                        // ORT vs LibTorch on the window
};


BenchExportResult bench_export(models::LiftingModel& model, const BenchExportOptions& options, std::ostream& out);

}  // namespace liftkit::exporting
