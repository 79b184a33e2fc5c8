#include "export/onnx_graph.h"

#include <fmt/format.h>

#include <set>

#include "core/error.h"

namespace liftkit::exporting {
namespace {

void set_dims(onnx::ValueInfoProto* info, const std::vector<Dim>& dims) {
  auto* tensor = info->mutable_type()->mutable_tensor_type();
  tensor->set_elem_type(onnx::TensorProto::FLOAT);
  auto* shape = tensor->mutable_shape();
  for (const Dim& d : dims) {
    auto* dim = shape->add_dim();
    if (std::holds_alternative<int64_t>(d))
      dim->set_dim_value(std::get<int64_t>(d));
    else
      dim->set_dim_param(std::get<std::string>(d));
  }
}

}  // namespace

OnnxGraph::OnnxGraph(const std::string& name, int64_t opset) {
  // IR version 7 goes with opsets 13-14, 8 with 15-17 (ONNX's versioning table).
  model_.set_ir_version(opset <= 14 ? 7 : 8);
  model_.set_producer_name("liftkit");
  model_.set_producer_version("0.1");
  auto* import = model_.add_opset_import();
  import->set_domain("");
  import->set_version(opset);
  graph_ = model_.mutable_graph();
  graph_->set_name(name);
}

std::string OnnxGraph::fresh(const std::string& hint) {
  const int64_t n = counters_[hint]++;
  return n == 0 ? hint : fmt::format("{}_{}", hint, n);
}

std::string OnnxGraph::input(const std::string& name, const std::vector<Dim>& dims) {
  set_dims(graph_->add_input(), dims);
  graph_->mutable_input(graph_->input_size() - 1)->set_name(name);
  counters_[name]++;
  return name;
}

void OnnxGraph::output(const std::string& value, const std::string& name, const std::vector<Dim>& dims) {
  // Graph outputs are named values; an Identity gives the last node's value its public name.
  auto* node = graph_->add_node();
  node->set_op_type("Identity");
  node->set_name(fresh("Identity"));
  node->add_input(value);
  node->add_output(name);
  auto* info = graph_->add_output();
  info->set_name(name);
  set_dims(info, dims);
}

std::string OnnxGraph::constant(const std::string& unscoped_key, const torch::Tensor& t) {
  const std::string key = scope_ + unscoped_key;
  if (auto it = constants_.find(key); it != constants_.end()) return it->second;
  const std::string name = fresh(key);
  auto* init = graph_->add_initializer();
  init->set_name(name);
  const torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
  for (int64_t s : c.sizes()) init->add_dims(s);
  if (c.scalar_type() == torch::kInt64) {
    init->set_data_type(onnx::TensorProto::INT64);
    init->set_raw_data(c.data_ptr(), static_cast<size_t>(c.numel()) * sizeof(int64_t));
  } else {
    const torch::Tensor f = c.to(torch::kFloat32).contiguous();
    init->set_data_type(onnx::TensorProto::FLOAT);
    init->set_raw_data(f.data_ptr(), static_cast<size_t>(f.numel()) * sizeof(float));
  }
  constants_[key] = name;
  return name;
}

std::string OnnxGraph::ints(const std::string& key, const std::vector<int64_t>& values) {
  return constant(key, torch::tensor(values, torch::kInt64));
}

std::string OnnxGraph::op(const std::string& type, const std::vector<std::string>& inputs,
                          const std::vector<Attr>& attrs) {
  auto* node = graph_->add_node();
  node->set_op_type(type);
  node->set_name(fresh(type));
  for (const auto& in : inputs) node->add_input(in);
  const std::string out = fresh(type + "_out");
  node->add_output(out);
  for (const Attr& a : attrs) {
    auto* attr = node->add_attribute();
    attr->set_name(a.name);
    if (std::holds_alternative<int64_t>(a.value)) {
      attr->set_type(onnx::AttributeProto::INT);
      attr->set_i(std::get<int64_t>(a.value));
    } else if (std::holds_alternative<float>(a.value)) {
      attr->set_type(onnx::AttributeProto::FLOAT);
      attr->set_f(std::get<float>(a.value));
    } else {
      attr->set_type(onnx::AttributeProto::INTS);
      for (int64_t v : std::get<std::vector<int64_t>>(a.value)) attr->add_ints(v);
    }
  }
  return out;
}

std::string OnnxGraph::reshape(const std::string& x, const std::vector<int64_t>& shape) {
  return op("Reshape", {x, ints(fmt::format("shape_{}", fmt::join(shape, "_")), shape)});
}

std::string OnnxGraph::transpose(const std::string& x, const std::vector<int64_t>& perm) {
  return op("Transpose", {x}, {{"perm", perm}});
}

std::string OnnxGraph::slice(const std::string& x, int64_t axis, int64_t start, int64_t end, int64_t step) {
  auto key = [](const char* what, int64_t v) { return fmt::format("slice_{}_{}", what, v < 0 ? "m" + std::to_string(-v) : std::to_string(v)); };
  std::vector<std::string> in{x, ints(key("start", start), {start}), ints(key("end", end), {end}),
                              ints(key("axis", axis), {axis})};
  if (step != 1) in.push_back(ints(key("step", step), {step}));
  return op("Slice", in);
}

void OnnxGraph::set_metadata(const std::string& key, const std::string& value) {
  auto* p = model_.add_metadata_props();
  p->set_key(key);
  p->set_value(value);
}

std::vector<std::string> OnnxGraph::op_types() const {
  std::set<std::string> types;
  for (const auto& n : graph_->node()) types.insert(n.op_type());
  return {types.begin(), types.end()};
}

}  // namespace liftkit::exporting
