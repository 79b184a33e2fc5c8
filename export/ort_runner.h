// Runs exported graphs on ONNX Runtime through node and export/ort/run_onnx.js (npm's
// onnxruntime-node; .ci/install puts it in export/ort/node_modules). For parity tests and
// `liftkit bench export`; liftkit itself never needs ONNX Runtime.
#pragma once

#include <string>
#include <vector>

#include <torch/torch.h>

#include "core/process.h"  // core::TempDir for the work directories

namespace liftkit::exporting {

// The runner script: `requested`, else $LIFTKIT_ORT_RUNNER, else <source tree>/export/ort/run_onnx.js; throws
// liftkit::Error naming what is missing (the script, node, or onnxruntime-node).
std::string find_ort_runner(const std::string& requested);

// Runs `model_path` on each float32 input (CPU tensors) with `threads` intra-op threads;
// files go to `work_dir`. Returns the graph's first output (or `output_name`) per input, in order. Throws liftkit::Error with node's
// message on failure.
std::vector<torch::Tensor> run_ort(const std::string& runner, const std::string& model_path,
                                   const std::string& work_dir, const std::vector<torch::Tensor>& inputs,
                                   int threads, const std::string& output_name = "");

// Times `repeats` runs of each input (after one warm-up); returns milliseconds per run.
std::vector<std::vector<double>> bench_ort(const std::string& runner, const std::string& model_path,
                                           const std::string& work_dir, const std::vector<torch::Tensor>& inputs,
                                           int threads, int repeats);

}  // namespace liftkit::exporting
