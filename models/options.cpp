// Field checks, cross-field rules, equality and printing of model configs (options.h), all
// derived from each family's one field list.
#include "models/options.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <string>
#include <type_traits>

#include "core/error.h"

namespace liftkit::models {

namespace checks {
std::string any_bool(const bool&) { return ""; }
std::string positive(const int64_t& v) { return v >= 1 ? "" : fmt::format("must be >= 1, got {}", v); }
std::string probability(const double& v) {
  return v >= 0.0 && v < 1.0 ? "" : fmt::format("must be in [0, 1), got {}", v);
}
std::string non_negative(const double& v) {
  return std::isfinite(v) && v >= 0.0 ? "" : fmt::format("must be finite and >= 0, got {}", v);
}
std::string odd_widths(const std::vector<int64_t>& v) {
  if (v.empty()) return "must not be empty: list at least one width (e.g. 3,3,3 for 27 frames)";
  for (size_t i = 0; i < v.size(); ++i) {
    if (v[i] < 1 || v[i] % 2 == 0 || v[i] > 243)
      return fmt::format(
          "must be odd and in [1, 243] so that every layer has a centre frame (e.g. 3,3,3 for 27 "
          "frames); got filter_widths[{}] = {}",
          i, v[i]);
  }
  return "";
}
std::string layer_indices(const std::vector<int64_t>& v) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (v[i] < 0) return fmt::format("must be >= 0, got [{}] = {}", i, v[i]);
    for (size_t j = 0; j < i; ++j)
      if (v[i] == v[j]) return fmt::format("lists layer {} twice", v[i]);
  }
  return "";
}
}  // namespace checks

namespace {

// The alternatives of FamilyOptions in order; default_options and model_families use it.
template <size_t I = 0>
void collect_families(std::vector<std::string>& out) {
  if constexpr (I < std::variant_size_v<FamilyOptions>) {
    out.emplace_back(std::variant_alternative_t<I, FamilyOptions>::kFamily);
    collect_families<I + 1>(out);
  }
}

template <size_t I = 0>
bool make_default(const std::string& name, FamilyOptions& out) {
  if constexpr (I < std::variant_size_v<FamilyOptions>) {
    using T = std::variant_alternative_t<I, FamilyOptions>;
    if (name == T::kFamily) {
      out = T{};
      return true;
    }
    return make_default<I + 1>(name, out);
  }
  return false;
}

std::string format_value(bool v) { return v ? "true" : "false"; }
std::string format_value(int64_t v) { return std::to_string(v); }
std::string format_value(double v) { return fmt::format("{}", v); }
std::string format_value(const std::vector<int64_t>& v) { return fmt::format("[{}]", fmt::join(v, ",")); }

// Cross-field rules, per family.
std::optional<ConfigProblem> family_problem(const VideoPose3DOptions&) { return std::nullopt; }

std::optional<ConfigProblem> family_problem(const GraphAttentionOptions& o) {
  // Frames left after layer i of the strided model: R / (w_0 * ... * w_i).
  int64_t frames = 1;
  for (int64_t w : o.filter_widths) frames *= w;
  std::vector<int64_t> after;
  for (int64_t w : o.filter_widths) after.push_back(frames /= w);
  for (int64_t layer : o.attention_layers) {
    if (layer >= static_cast<int64_t>(after.size()))
      return ConfigProblem{"attention_layers",
                           fmt::format("names layer {}, but filter_widths has only layers 0..{}", layer,
                                       after.size() - 1)};
    if (after[static_cast<size_t>(layer)] < 2)
      return ConfigProblem{"attention_layers",
                           fmt::format("names layer {}, after which a sample has a single frame field: "
                                       "attention over one node does nothing (use layers with T' >= 2)",
                                       layer)};
  }
  return std::nullopt;
}

std::optional<ConfigProblem> family_problem(const GcnAttentionOptions& o) {
  if (o.channels % 8 != 0)
    return ConfigProblem{"channels", fmt::format("must be a multiple of 8 (the narrowest block has "
                                                 "channels / 8), got {}",
                                                 o.channels)};
  if (o.modulation_blocks > 8)
    return ConfigProblem{"modulation_blocks",
                         fmt::format("must be a block count 0..8 (0: no modulation), got {}", o.modulation_blocks)};
  if (o.dropout_first_block > 8)
    return ConfigProblem{"dropout_first_block",
                         fmt::format("must be a block index 0..8 (8: no dropout), got {}", o.dropout_first_block)};
  return std::nullopt;
}

// Sizes that would make LibTorch allocate absurd memory are refused up front, naming the
// key and the limit. Every family has `channels` and `filter_widths`; a layer of width w
// holds about w * channels^2 weights, so the estimate is channels^2 * (sum of widths + 1).
constexpr int64_t kMaxChannels = 65536;
constexpr double kMaxParameters = 1e9;
constexpr int64_t kMaxReceptiveField = 100000;  // frames; the published models use <= 243

std::optional<ConfigProblem> size_problem(const FamilyOptions& options) {
  int64_t channels = 0;
  const std::vector<int64_t>* widths = nullptr;
  for_each_field(options, [&](const char* key, const auto& value, const char*, auto) {
    using T = std::decay_t<decltype(value)>;
    if constexpr (std::is_same_v<T, int64_t>) {
      if (std::string(key) == "channels") channels = value;
    } else if constexpr (std::is_same_v<T, std::vector<int64_t>>) {
      if (std::string(key) == "filter_widths") widths = &value;
    }
  });
  if (channels > kMaxChannels)
    return ConfigProblem{"channels", fmt::format("is {}, over the limit of {} (the published models use 1024)",
                                                 channels, kMaxChannels)};
  const std::vector<int64_t> none;
  if (widths == nullptr) widths = &none;  // a per-frame family: about two C x C layers
  double receptive = 1, width_sum = widths->empty() ? 2 : 1;
  for (int64_t w : *widths) {
    receptive *= static_cast<double>(w);
    width_sum += static_cast<double>(w);
  }
  if (receptive > static_cast<double>(kMaxReceptiveField))
    return ConfigProblem{"filter_widths",
                         fmt::format("give a receptive field of {:g} frames, over the limit of {} (the product "
                                     "of the widths; 3,3,3,3,3 gives 243)",
                                     receptive, kMaxReceptiveField)};
  const double parameters = static_cast<double>(channels) * static_cast<double>(channels) * width_sum;
  if (parameters > kMaxParameters)
    return ConfigProblem{"channels", fmt::format("= {}{} gives about {:.3g} parameters, over the limit of {:g}",
                                                 channels,
                                                 widths->empty() ? std::string()
                                                                 : fmt::format(" with filter_widths [{}]",
                                                                               fmt::join(*widths, ",")),
                                                 parameters, kMaxParameters)};
  return std::nullopt;
}

}  // namespace

bool JointLayout::operator==(const JointLayout& o) const {
  return num_joints_in == o.num_joints_in && num_joints_out == o.num_joints_out &&
         parents == o.parents && joints_left == o.joints_left && joints_right == o.joints_right;
}

const char* ModelConfig::family() const {
  return std::visit([](const auto& o) { return std::decay_t<decltype(o)>::kFamily; }, options);
}

bool ModelConfig::operator==(const ModelConfig& o) const {
  if (options.index() != o.options.index() || !(joints == o.joints)) return false;
  std::vector<std::string> a = describe_fields(options), b = describe_fields(o.options);
  return a == b;
}

std::vector<std::string> model_families() {
  std::vector<std::string> out;
  collect_families(out);
  return out;
}

FamilyOptions default_options(const std::string& family) {
  FamilyOptions out;
  if (!make_default(family, out))
    throw UsageError(fmt::format("unknown model family '{}'; known families: {}", family,
                                 fmt::join(model_families(), ", ")));
  return out;
}

std::optional<ConfigProblem> find_options_problem(const FamilyOptions& options) {
  std::optional<ConfigProblem> problem;
  for_each_field(options, [&](const char* key, const auto& value, const char*, auto check) {
    if (problem) return;
    const std::string what = check(value);
    if (!what.empty()) problem = ConfigProblem{key, what};
  });
  if (problem) return problem;
  if (auto size = size_problem(options)) return size;
  return std::visit([](const auto& o) { return family_problem(o); }, options);
}

std::optional<ConfigProblem> find_config_problem(const ModelConfig& cfg) {
  if (auto problem = find_options_problem(cfg.options)) return problem;
  const JointLayout& j = cfg.joints;
  if (j.num_joints_in < 1 || j.num_joints_in > 4096)
    return ConfigProblem{"num_joints_in", fmt::format("must be in [1, 4096], got {}", j.num_joints_in)};
  if (j.num_joints_out < 1 || j.num_joints_out > 4096)
    return ConfigProblem{"num_joints_out", fmt::format("must be in [1, 4096], got {}", j.num_joints_out)};
  if (std::holds_alternative<GcnAttentionOptions>(cfg.options)) {
    if (j.num_joints_in != j.num_joints_out)
      return ConfigProblem{"num_joints_out",
                           fmt::format("gcn_attention maps each joint to itself: needs as many output "
                                       "as input joints, got {} -> {}",
                                       j.num_joints_in, j.num_joints_out)};
    if (cfg.get<GcnAttentionOptions>().skeleton) {
      if (static_cast<int64_t>(j.parents.size()) != j.num_joints_in)
        return ConfigProblem{"skeleton",
                             fmt::format("needs the data's skeleton: parents for all {} joints, got {} "
                                         "(set skeleton = false to train without A)",
                                         j.num_joints_in, j.parents.size())};
      for (size_t i = 0; i < j.parents.size(); ++i)
        if (j.parents[i] < -1 || j.parents[i] >= j.num_joints_in || j.parents[i] == static_cast<int>(i))
          return ConfigProblem{"skeleton", fmt::format("parents[{}] = {} is not a joint index or -1", i,
                                                       j.parents[i])};
    }
  }
  return std::nullopt;
}

void raise_config_problem(const ConfigProblem& problem) {
  throw UsageError("model config: " + problem.key + " " + problem.message);
}

std::vector<std::string> describe_fields(const FamilyOptions& options) {
  std::vector<std::string> out;
  for_each_field(options, [&](const char* key, const auto& value, const char*, auto) {
    out.push_back(std::string(key) + "=" + format_value(value));
  });
  return out;
}

std::string describe(const ModelConfig& cfg) {
  return fmt::format("{} {} joints {}->{}", cfg.family(), fmt::join(describe_fields(cfg.options), " "),
                     cfg.joints.num_joints_in, cfg.joints.num_joints_out);
}

}  // namespace liftkit::models
