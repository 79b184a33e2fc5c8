// The family table: one explicit row per model family, keyed by its config name, in the
// order of the FamilyOptions alternatives (options.h).
#include <fmt/format.h>

#include "core/error.h"
#include "models/gcn_attention.h"
#include "models/graph_attention.h"
#include "models/model.h"
#include "models/temporal_model.h"

namespace liftkit::models {
namespace {

struct Family {
  const char* name;
  const char* summary;
  bool windowed;  // the Dense variant runs one R-frame window per output frame
  LiftingModel (*make)(const ModelConfig&, Variant);
  double (*training_flops_per_frame)(const ModelConfig&);
  double (*dense_flops_per_frame)(const ModelConfig&);
};

// The rows, checked once against the FamilyOptions alternatives by name and order.
std::vector<Family> checked(std::vector<Family> table) {
  const std::vector<std::string> names = model_families();
  LIFTKIT_ASSERT(table.size() == names.size(), "every FamilyOptions alternative needs a row in the family table");
  for (size_t i = 0; i < table.size(); ++i)
    LIFTKIT_ASSERT(names[i] == table[i].name,
                   fmt::format("family table row {} is '{}', the options alternative '{}'", i, table[i].name, names[i]));
  return table;
}

const std::vector<Family>& family_table() {
  static const std::vector<Family> table = checked({
      {VideoPose3DOptions::kFamily, "temporal dilated convolutions (Pavllo et al. 2019)", false,
       &make_temporal_model, &temporal_training_flops_per_frame, &temporal_dense_flops_per_frame},
      {GraphAttentionOptions::kFamily,
       "single-frame VideoPose3D with frame-field graph attention; evaluated window by window", true,
       &make_graph_attention_model, &graph_attention_flops_per_frame, &graph_attention_flops_per_frame},
      {GcnAttentionOptions::kFamily,
       "per-frame graph convolution over the joints + temporal convolution, dense like VideoPose3D", false,
       &make_gcn_attention_model, &gcn_training_flops_per_frame, &gcn_dense_flops_per_frame},
  });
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

LiftingModel make_model(const ModelConfig& cfg, Variant variant) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  return find_family(cfg.family()).make(cfg, variant);
}

std::string family_summary(const std::string& family) { return find_family(family).summary; }

bool evaluated_by_window(const std::string& family) { return find_family(family).windowed; }

// Registered parameters only (weights, BN affine, biases); BN running statistics are
// buffers and are not counted.
int64_t count_parameters(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) n += p.numel();
  return n;
}

double training_flops_per_frame(const ModelConfig& cfg) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  return find_family(cfg.family()).training_flops_per_frame(cfg);
}

double dense_flops_per_frame(const ModelConfig& cfg) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  return find_family(cfg.family()).dense_flops_per_frame(cfg);
}

JointLayout joint_layout(const data::Skeleton& skeleton) {
  JointLayout j;
  j.num_joints_in = j.num_joints_out = skeleton.num_joints();
  j.parents = skeleton.parents;
  j.joints_left = skeleton.joints_left;
  j.joints_right = skeleton.joints_right;
  return j;
}

torch::Tensor crop_window(const torch::Tensor& x, const models::TemporalGeometry& outer,
                          const models::TemporalGeometry& inner, int64_t dim) {
  LIFTKIT_ASSERT(outer.covers(inner), "the inner window is wider");
  if (inner.past == outer.past && inner.future == outer.future) return x;
  const int64_t drop_front = outer.past - inner.past, drop_back = outer.future - inner.future;
  return x.narrow(dim, drop_front, x.size(dim) - drop_front - drop_back);
}

}  // namespace liftkit::models
