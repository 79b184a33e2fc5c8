// Model checkpoints: the family, each of its fields (options.h) and the joint layout as
// IValues under "model/config/...", the weights
// (parameters and buffers, nested per submodule as Module::save writes them) under
// "model/weights", so either variant of the same config can be rebuilt; and two 64-bit
// checksums, "model/config_checksum" over the config values and "model/weights_checksum"
// over every tensor's name, dtype, shape and bytes. LibTorch does not check the zip's CRCs
// (its miniz is built without them), so without these a flipped byte inside a tensor loads
// as a valid, wrong model. Checkpoints written before the checksums still read, unchecked.
#include <fmt/format.h>

#include <algorithm>
#include <cstring>
#include <optional>
#include <set>
#include <type_traits>
#include <utility>

#include "core/error.h"
#include "models/model.h"
#include "models/checksum.h"

namespace liftkit::models {
namespace {

const std::string kConfig = "model/config/";
const std::string kWeights = "model/weights";
const std::string kConfigChecksum = "model/config_checksum";
const std::string kWeightsChecksum = "model/weights_checksum";

// Keys a checkpoint lacks because it predates them: not in its checksum, read as the family's
// value for old checkpoints (options.h, visit_keys_absent_from_old_checkpoints).
using AbsentKeys = std::set<std::string>;

int64_t config_checksum(const ModelConfig& cfg, const AbsentKeys& absent = {}) {
  Checksum sum;
  sum.add(std::string(cfg.family()));
  for_each_field(cfg.options, [&](const char* key, const auto& value, const char*, auto) {
    if (absent.count(key)) return;
    sum.add(std::string(key));
    sum.add(value);
  });
  const JointLayout& j = cfg.joints;
  sum.add(j.num_joints_in);
  sum.add(j.num_joints_out);
  sum.add(j.parents);
  sum.add(j.joints_left);
  sum.add(j.joints_right);
  return sum.value();
}

// The weights checksum combines one checksum per tensor in the order of their full names
// ("blocks.0.conv.weight"), so it does not depend on the order the modules register them in
// (the Training and Dense variants may differ there).
using NamedSums = std::vector<std::pair<std::string, int64_t>>;

int64_t combine(NamedSums sums) {
  std::sort(sums.begin(), sums.end());
  Checksum sum;
  for (const auto& [name, value] : sums) {
    sum.add(name);
    sum.add(value);
  }
  return sum.value();
}

int64_t tensor_checksum(const std::string& name, const torch::Tensor& t) {
  Checksum sum;
  sum.add(name, t);
  return sum.value();
}

int64_t weights_checksum(torch::nn::Module& module) {
  NamedSums sums;
  for (const auto& p : module.named_parameters(/*recurse=*/true))
    sums.emplace_back(p.key(), tensor_checksum(p.key(), p.value()));
  for (const auto& b : module.named_buffers(/*recurse=*/true))
    sums.emplace_back(b.key(), tensor_checksum(b.key(), b.value()));
  return combine(std::move(sums));
}

[[noreturn]] void damaged(const std::string& what) {
  throw Error(fmt::format("checkpoint: {} do not match the checksum written with them: the file is "
                          "damaged (flipped or overwritten bytes); use another copy",
                          what));
}

// The stored checksum under `key`, or nothing for a checkpoint from before checksums.
std::optional<int64_t> read_checksum(torch::serialize::InputArchive& archive, const std::string& key) {
  c10::IValue v;
  if (!archive.try_read(key, v)) return std::nullopt;
  if (!v.isInt()) damaged("the model's checksums");
  return v.toInt();
}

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

void read_field(torch::serialize::InputArchive& a, const std::string& name, bool& out) {
  const c10::IValue v = read_value(a, name);
  if (!v.isBool()) wrong_type(name, "a bool", v);
  out = v.toBool();
}
void read_field(torch::serialize::InputArchive& a, const std::string& name, int64_t& out) {
  out = read_int(a, name);
}
void read_field(torch::serialize::InputArchive& a, const std::string& name, double& out) {
  const c10::IValue v = read_value(a, name);
  if (!v.isDouble()) wrong_type(name, "a float", v);
  out = v.toDouble();
}
void read_field(torch::serialize::InputArchive& a, const std::string& name, std::vector<int64_t>& out) {
  const c10::IValue v = read_value(a, name);
  if (!v.isIntList()) wrong_type(name, "a list of integers", v);
  out = v.toIntVector();
}

std::vector<int64_t> to_int64(const std::vector<int>& v) { return {v.begin(), v.end()}; }

// Whether a family's options list keys that old checkpoints lack.
struct IgnoreAbsentKey {
  template <class SetOld>
  void operator()(const char*, SetOld&&) const {}
};
template <class T, class = void>
struct HasKeysAbsentFromOldCheckpoints : std::false_type {};
template <class T>
struct HasKeysAbsentFromOldCheckpoints<
    T, std::void_t<decltype(T::visit_keys_absent_from_old_checkpoints(std::declval<T&>(), IgnoreAbsentKey{}))>>
    : std::true_type {};

// Sets every such key the archive lacks to its old value and returns their names.
AbsentKeys read_absent_keys(torch::serialize::InputArchive& archive, FamilyOptions& options) {
  AbsentKeys absent;
  std::visit(
      [&](auto& o) {
        using T = std::decay_t<decltype(o)>;
        if constexpr (HasKeysAbsentFromOldCheckpoints<T>::value) {
          T::visit_keys_absent_from_old_checkpoints(o, [&](const char* key, auto&& set_old) {
            c10::IValue v;
            if (archive.try_read(kConfig + key, v)) return;
            set_old();
            absent.insert(key);
          });
        }
      },
      options);
  return absent;
}

std::vector<int> read_optional_ints(torch::serialize::InputArchive& a, const std::string& name) {
  c10::IValue v;
  if (!a.try_read(kConfig + name, v)) return {};
  if (!v.isIntList()) wrong_type(name, "a list of integers", v);
  std::vector<int> out;
  for (int64_t x : v.toIntVector()) {
    if (x < INT32_MIN || x > INT32_MAX)
      throw Error(fmt::format("checkpoint: '{}{}' holds {}, not a joint index", kConfig, name, x));
    out.push_back(static_cast<int>(x));
  }
  return out;
}

// Copies every parameter and buffer of `module` from `in`, recursing into children the
// way Module::save nested them. Unlike Module::load, a shape mismatch is an error here
// rather than a silent replacement of the tensor.
void load_module(torch::serialize::InputArchive& in, torch::nn::Module& module,
                 const std::string& prefix, NamedSums& sums) {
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
    sums.emplace_back(prefix + name, tensor_checksum(prefix + name, src));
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
    load_module(sub, *child.value(), prefix + child.key() + ".", sums);
  }
}

}  // namespace

void write_model(torch::serialize::OutputArchive& archive, LiftingModel& model) {
  const ModelConfig& cfg = model->config();
  archive.write(kConfig + "family", c10::IValue(std::string(cfg.family())));
  for_each_field(cfg.options, [&](const char* key, const auto& value, const char*, auto) {
    archive.write(kConfig + key, c10::IValue(value));
  });
  const JointLayout& j = cfg.joints;
  archive.write(kConfig + "num_joints_in", c10::IValue(j.num_joints_in));
  archive.write(kConfig + "num_joints_out", c10::IValue(j.num_joints_out));
  archive.write(kConfig + "joint_parents", c10::IValue(to_int64(j.parents)));
  archive.write(kConfig + "joints_left", c10::IValue(to_int64(j.joints_left)));
  archive.write(kConfig + "joints_right", c10::IValue(to_int64(j.joints_right)));
  archive.write(kConfigChecksum, c10::IValue(config_checksum(cfg)));
  torch::serialize::OutputArchive weights;
  model->save(weights);
  archive.write(kWeights, weights);
  archive.write(kWeightsChecksum, c10::IValue(weights_checksum(*model)));
}

ModelConfig read_model_config(torch::serialize::InputArchive& archive) {
  ModelConfig cfg;
  const c10::IValue family = read_value(archive, "family");
  if (!family.isString()) wrong_type("family", "a string", family);
  try {
    cfg.options = default_options(family.toStringRef());
  } catch (const UsageError& e) {
    throw Error(fmt::format("checkpoint: '{}family': {}", kConfig, e.what()));
  }
  const AbsentKeys absent = read_absent_keys(archive, cfg.options);
  for_each_field(cfg.options, [&](const char* key, auto& value, const char*, auto) {
    if (!absent.count(key)) read_field(archive, key, value);
  });
  JointLayout& j = cfg.joints;
  j.num_joints_in = read_int(archive, "num_joints_in");
  j.num_joints_out = read_int(archive, "num_joints_out");
  // Checkpoints from before the joint layout was recorded have none (VideoPose3D needs none).
  j.parents = read_optional_ints(archive, "joint_parents");
  j.joints_left = read_optional_ints(archive, "joints_left");
  j.joints_right = read_optional_ints(archive, "joints_right");
  // Before the config's own checks: a damaged value should say so, not "must be in [0, 1)".
  if (auto stored = read_checksum(archive, kConfigChecksum); stored && *stored != config_checksum(cfg, absent))
    damaged("the model config values (model/config/...)");
  if (auto problem = find_config_problem(cfg))
    throw Error(fmt::format("checkpoint: '{}{}' {}", kConfig, problem->key, problem->message));
  return cfg;
}

void read_model_weights(torch::serialize::InputArchive& archive, LiftingModel& model) {
  torch::serialize::InputArchive weights;
  if (!archive.try_read(kWeights, weights)) {
    throw Error(
        fmt::format("checkpoint: no '{}' entry; is this a liftkit model checkpoint?", kWeights));
  }
  NamedSums sums;
  load_module(weights, *model, "", sums);
  if (auto stored = read_checksum(archive, kWeightsChecksum); stored && *stored != combine(std::move(sums)))
    damaged("the model weights (model/weights/...)");
}

}  // namespace liftkit::models
