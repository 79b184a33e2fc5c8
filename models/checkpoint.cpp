// Model checkpoints: the ModelConfig as IValues under "model/config/...", the weights
// (parameters and buffers, nested per submodule as Module::save writes them) under
// "model/weights", so either variant of the same config can be rebuilt.
#include <fmt/format.h>

#include "data/error.h"
#include "models/model.h"

namespace liftkit::models {
namespace {

const std::string kConfig = "model/config/";
const std::string kWeights = "model/weights";

c10::IValue read_value(torch::serialize::InputArchive& archive, const std::string& name) {
  c10::IValue v;
  if (!archive.try_read(kConfig + name, v)) {
    throw Error(fmt::format("checkpoint: no '{}{}' entry; is this a liftkit model checkpoint?",
                            kConfig, name));
  }
  return v;
}

[[noreturn]] void wrong_type(const std::string& name, const char* expected, const c10::IValue& v) {
  throw Error(fmt::format("checkpoint: '{}{}' should be {}, found {}", kConfig, name, expected,
                          v.tagKind()));
}

int64_t read_int(torch::serialize::InputArchive& a, const std::string& name) {
  const c10::IValue v = read_value(a, name);
  if (!v.isInt()) wrong_type(name, "an integer", v);
  return v.toInt();
}

// Copies every parameter and buffer of `module` from `in`, recursing into children the
// way Module::save nested them. Unlike Module::load, a shape mismatch is an error here
// rather than a silent replacement of the tensor.
void load_module(torch::serialize::InputArchive& in, torch::nn::Module& module,
                 const std::string& prefix) {
  auto load = [&](const std::string& name, torch::Tensor& dst, bool is_buffer) {
    torch::Tensor src;
    if (!in.try_read(name, src, is_buffer)) {
      throw Error(fmt::format("checkpoint: missing '{}/{}{}' ({} {})", kWeights, prefix, name,
                              is_buffer ? "buffer" : "parameter", fmt::join(dst.sizes(), "x")));
    }
    if (src.sizes() != dst.sizes()) {
      throw Error(fmt::format(
          "checkpoint: '{}/{}{}' has shape [{}], the model expects [{}]; "
          "was it written for another model config?",
          kWeights, prefix, name, fmt::join(src.sizes(), ", "), fmt::join(dst.sizes(), ", ")));
    }
    torch::NoGradGuard no_grad;
    dst.copy_(src);
  };
  for (auto& p : module.named_parameters(/*recurse=*/false)) load(p.key(), p.value(), false);
  for (auto& b : module.named_buffers(/*recurse=*/false)) load(b.key(), b.value(), true);
  for (auto& child : module.named_children()) {
    torch::serialize::InputArchive sub;
    if (!in.try_read(child.key(), sub)) {
      throw Error(
          fmt::format("checkpoint: missing module '{}/{}{}'", kWeights, prefix, child.key()));
    }
    load_module(sub, *child.value(), prefix + child.key() + ".");
  }
}

}  // namespace

void write_model(torch::serialize::OutputArchive& archive, LiftingModel& model) {
  const ModelConfig& cfg = model->config();
  archive.write(kConfig + "family", c10::IValue(cfg.family));
  archive.write(kConfig + "filter_widths", c10::IValue(cfg.filter_widths));
  archive.write(kConfig + "channels", c10::IValue(cfg.channels));
  archive.write(kConfig + "dropout", c10::IValue(cfg.dropout));
  archive.write(kConfig + "causal", c10::IValue(cfg.causal));
  archive.write(kConfig + "num_joints_in", c10::IValue(cfg.num_joints_in));
  archive.write(kConfig + "num_joints_out", c10::IValue(cfg.num_joints_out));
  torch::serialize::OutputArchive weights;
  model->save(weights);
  archive.write(kWeights, weights);
}

ModelConfig read_model_config(torch::serialize::InputArchive& archive) {
  ModelConfig cfg;
  const c10::IValue family = read_value(archive, "family");
  if (!family.isString()) wrong_type("family", "a string", family);
  cfg.family = family.toStringRef();
  const c10::IValue widths = read_value(archive, "filter_widths");
  if (!widths.isIntList()) wrong_type("filter_widths", "a list of integers", widths);
  cfg.filter_widths = widths.toIntVector();
  cfg.channels = read_int(archive, "channels");
  const c10::IValue dropout = read_value(archive, "dropout");
  if (!dropout.isDouble()) wrong_type("dropout", "a float", dropout);
  cfg.dropout = dropout.toDouble();
  const c10::IValue causal = read_value(archive, "causal");
  if (!causal.isBool()) wrong_type("causal", "a bool", causal);
  cfg.causal = causal.toBool();
  cfg.num_joints_in = read_int(archive, "num_joints_in");
  cfg.num_joints_out = read_int(archive, "num_joints_out");
  return cfg;
}

void read_model_weights(torch::serialize::InputArchive& archive, LiftingModel& model) {
  torch::serialize::InputArchive weights;
  if (!archive.try_read(kWeights, weights)) {
    throw Error(
        fmt::format("checkpoint: no '{}' entry; is this a liftkit model checkpoint?", kWeights));
  }
  load_module(weights, *model, "");
}

}  // namespace liftkit::models
