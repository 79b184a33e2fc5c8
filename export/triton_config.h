// Triton Inference Server model repositories: the config.pbtxt text (Triton's ModelConfig in
// protobuf text format, onnxruntime backend) and a crash-safe writer of DIR/NAME/<version>/.
// Torch-free, and protobuf stays in the .cpp; docs/serving.md shows how to serve what this writes.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace liftkit::exporting {

// One graph input or output as the ONNX graph declares it.
struct TensorSpec {
  std::string name;                     // e.g. "keypoints_2d"
  std::string data_type = "TYPE_FP32";  // Triton's DataType enum name: TYPE_BOOL ... TYPE_BF16
  std::vector<int64_t> dims;            // full ONNX shape, -1 for a dynamic axis, axis 0 = batch;
                                        // e.g. [-1, -1, 17, 2] for keypoints_2d [B, T, J, 2]
};

struct TritonOptions {
  std::string name;          // model name = directory name: [A-Za-z0-9_.-]+, not "." or ".."
  int64_t instances = 1;     // instance_group count, 1 .. 2^31-1
  std::string kind = "cpu";  // "cpu" -> KIND_CPU, "gpu" -> KIND_GPU
  int64_t max_batch = 0;     // 0: no implicit batch axis (dims keep axis 0, as -1);
                             // > 0: axis 0 of every tensor must be -1 and is left out of dims
                             // (Triton's implicit batch axis), and dynamic batching is on
};

// The config.pbtxt text, as protobuf's TextFormat prints the ModelConfig message below three
// `#` comment lines: name, platform "onnxruntime_onnx" and backend "onnxruntime" (both,
// consistent: Triton's core derives either from the other, older servers read only the
// platform), max_batch_size (left out when 0, proto3's default), input / output with data_type
// and dims, dynamic_batching {} when max_batch > 0, and one instance_group { kind count }.
// Throws liftkit::UsageError for bad options (name, instances, kind, max_batch, or a
// max_batch > 0 on a tensor whose axis 0 is not dynamic) and liftkit::Error for tensor specs
// Triton cannot declare (no inputs or outputs, an empty name or shape, a repeated name, an
// unknown data type, a dimension other than -1 or >= 1).
std::string triton_config_text(const TritonOptions& options, const std::vector<TensorSpec>& inputs,
                               const std::vector<TensorSpec>& outputs);

struct TritonModelWritten {
  std::string model_dir;    // REPO/NAME
  std::string version_dir;  // REPO/NAME/<version>
  std::string onnx_path;    // REPO/NAME/<version>/model.onnx
  std::string config_path;  // REPO/NAME/config.pbtxt
  int64_t version = 0;      // 1 for a new model
  bool config_written = false;  // false when an identical config.pbtxt was already there
};

// Adds a version of model `options.name` to the Triton repository `repo`:
//  - creates repo/ and repo/name/ if needed;
//  - refuses (liftkit::Error naming config.pbtxt and what differs, or the line:column where
//    protobuf's text parser failed) when an existing config.pbtxt is unreadable or declares
//    a different interface, because every version of one Triton model is served with that
//    one file. "Different" means: another runtime (a platform other than "onnxruntime_onnx"
//    or a backend other than "onnxruntime"; empty is fine), or another set of input or output
//    names, or, for a tensor of the same name, another data type or another full shape (the
//    batch axis restored as -1 when that config's max_batch_size > 0, so --max-batch may
//    change). Order of tensors and every other setting are not compared, and Triton's fields
//    outside liftkit's schema subset (export/triton/model_config.proto) are skipped:
//    --instances, --kind and --max-batch may change, and then config.pbtxt is rewritten
//    (replacing hand edits);
//  - picks the next version: 1 + the largest numeric subdirectory, 1 when none. Numeric as
//    Triton reads it: digits only, no leading zero ("0", "007", "2.tmp-…" are ignored);
//  - calls write_onnx(path) with path = "<version dir>.tmp-<pid>/model.onnx", a directory
//    Triton ignores, checks it wrote a non-empty file, renames the directory into place
//    (never over an existing one) and writes config.pbtxt atomically (untouched if equal).
// Nothing half-written is left on any failure, exceptions from write_onnx included (they
// propagate unchanged): the temporary directory, a version directory already renamed into
// place, and repo/ and repo/name/ if this call created them, are removed.
TritonModelWritten write_triton_model(
    const std::string& repo, const TritonOptions& options, const std::vector<TensorSpec>& inputs,
    const std::vector<TensorSpec>& outputs,
    const std::function<void(const std::string& onnx_path)>& write_onnx);

}  // namespace liftkit::exporting
