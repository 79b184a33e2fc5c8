// A small builder for ONNX graphs on ONNX's own protobuf API (libonnx-dev): named values,
// initializers from tensors, one node per call. The family exporters (onnx_families.cpp)
// describe a model through it; nothing here knows about models.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <variant>
#include <vector>

#include <onnx/onnx_pb.h>
#include <torch/torch.h>

namespace liftkit::exporting {

// One axis of a graph input or output: a fixed size or a named dynamic axis.
using Dim = std::variant<int64_t, std::string>;

// A node attribute: int, float or a list of ints.
struct Attr {
  std::string name;
  std::variant<int64_t, float, std::vector<int64_t>> value;
};

class OnnxGraph {
 public:
  OnnxGraph(const std::string& name, int64_t opset);

  // A float32 graph input / output with these axes.
  std::string input(const std::string& name, const std::vector<Dim>& dims);
  void output(const std::string& value, const std::string& name, const std::vector<Dim>& dims);

  // An initializer holding `t` (float32 or int64, copied to the CPU). `key` names it: a
  // second call with the same key returns the first one's value (the flipped copy of a
  // network in a TTA graph shares its weights).
  std::string constant(const std::string& key, const torch::Tensor& t);
  std::string ints(const std::string& key, const std::vector<int64_t>& values);  // int64 [N]
  bool has_constant(const std::string& key) const { return constants_.count(scope_ + key) > 0; }
  // A prefix for the keys of later constants ("trajectory/"): a second network in the same
  // graph gets initializers of its own although its emitter names its weights alike.
  void set_key_scope(const std::string& scope) { scope_ = scope; }

  // Adds one node with a single output; returns the output's value name.
  std::string op(const std::string& type, const std::vector<std::string>& inputs,
                 const std::vector<Attr>& attrs = {});

  // Common nodes.
  std::string reshape(const std::string& x, const std::vector<int64_t>& shape);  // 0 = keep, -1 = infer
  std::string transpose(const std::string& x, const std::vector<int64_t>& perm);
  // x[start:end:step] along `axis`, all bounds constants (end may be negative or INT64_MAX).
  std::string slice(const std::string& x, int64_t axis, int64_t start, int64_t end, int64_t step = 1);
  std::string add(const std::string& a, const std::string& b) { return op("Add", {a, b}); }
  std::string mul(const std::string& a, const std::string& b) { return op("Mul", {a, b}); }
  std::string matmul(const std::string& a, const std::string& b) { return op("MatMul", {a, b}); }
  std::string relu(const std::string& x) { return op("Relu", {x}); }

  void set_metadata(const std::string& key, const std::string& value);
  onnx::ModelProto& model() { return model_; }
  // The op types used so far, for the exporter's allow-list check.
  std::vector<std::string> op_types() const;

 private:
  std::string fresh(const std::string& hint);
  onnx::ModelProto model_;
  onnx::GraphProto* graph_;
  std::map<std::string, std::string> constants_;  // scoped key -> value name
  std::string scope_;
  std::map<std::string, int64_t> counters_;
};

}  // namespace liftkit::exporting
