// The family table: one explicit row per model family, keyed by its config name.
#include <fmt/format.h>

#include "data/error.h"
#include "models/model.h"
#include "models/temporal_model.h"

namespace liftkit::models {
namespace {

struct Family {
  const char* name;
  LiftingModel (*make)(const ModelConfig&, Variant);
  std::optional<ConfigProblem> (*config_problem)(const ModelConfig&);
  double (*training_flops_per_frame)(const ModelConfig&);
  double (*dense_flops_per_frame)(const ModelConfig&);
};

// Later families ("frame_field_attention", "gcn_attention") add one row each.
const std::vector<Family>& family_table() {
  static const std::vector<Family> table{
      {"videopose3d", &make_temporal_model, &temporal_config_problem, &temporal_training_flops_per_frame,
       &temporal_dense_flops_per_frame},
  };
  return table;
}

const Family& find_family(const std::string& name) {
  for (const auto& f : family_table()) {
    if (name == f.name) return f;
  }
  throw UsageError(fmt::format("unknown model family '{}'; known families: {}", name,
                               fmt::join(model_families(), ", ")));
}

}  // namespace

std::vector<std::string> model_families() {
  std::vector<std::string> names;
  for (const auto& f : family_table()) names.emplace_back(f.name);
  return names;
}

std::optional<ConfigProblem> find_config_problem(const ModelConfig& cfg) {
  for (const auto& f : family_table()) {
    if (cfg.family == f.name) return f.config_problem(cfg);
  }
  return ConfigProblem{"family", fmt::format("'{}' is not a known family; known: {}", cfg.family,
                                             fmt::join(model_families(), ", "))};
}

void raise_config_problem(const ConfigProblem& problem) {
  throw UsageError("model config: " + problem.key + " " + problem.message);
}

LiftingModel make_model(const ModelConfig& cfg, Variant variant) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  return find_family(cfg.family).make(cfg, variant);
}

// Registered parameters only (weights, BN affine, biases); BN running statistics are
// buffers and are not counted.
int64_t count_parameters(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) n += p.numel();
  return n;
}

double training_flops_per_frame(const ModelConfig& cfg) {
  return find_family(cfg.family).training_flops_per_frame(cfg);
}

double dense_flops_per_frame(const ModelConfig& cfg) {
  return find_family(cfg.family).dense_flops_per_frame(cfg);
}

}  // namespace liftkit::models
