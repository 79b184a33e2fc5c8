// Helpers shared by the model tests: small configs, randomised weights, weight copies.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <type_traits>
#include <variant>

#include "models/model.h"

namespace liftkit::models::test {

// A temporal model small enough to run in milliseconds.
inline ModelConfig small_config(std::vector<int64_t> widths = {3, 3, 3}, bool causal = false,
                                double dropout = 0.0) {
  ModelConfig cfg;
  cfg.get<models::VideoPose3DOptions>().filter_widths = std::move(widths);
  cfg.get<models::VideoPose3DOptions>().channels = 16;
  cfg.get<models::VideoPose3DOptions>().dropout = dropout;
  cfg.get<models::VideoPose3DOptions>().causal = causal;
  cfg.joints.num_joints_in = 5;
  cfg.joints.num_joints_out = 4;
  return cfg;
}

// 5 joints: a root, two chains of two; 1/2 mirror 3/4.
inline JointLayout tiny_joints() {
  JointLayout j;
  j.num_joints_in = j.num_joints_out = 5;
  j.parents = {-1, 0, 1, 0, 3};
  j.joints_left = {1, 2};
  j.joints_right = {3, 4};
  return j;
}

// `family` on tiny_joints() without dropout: `channels` wide (GCNAttention: `gcn_channels`),
// the temporal families with filter widths 3, 3, 3.
inline ModelConfig tiny_config(const std::string& family, int64_t channels, int64_t gcn_channels) {
  ModelConfig cfg;
  cfg.options = default_options(family);
  cfg.joints = tiny_joints();
  std::visit(
      [&](auto& o) {
        using T = std::decay_t<decltype(o)>;
        o.dropout = 0.0;
        if constexpr (std::is_same_v<T, GcnAttentionOptions>) {
          o.channels = gcn_channels;
        } else {
          o.channels = channels;
          o.filter_widths = {3, 3, 3};
        }
      },
      cfg.options);
  return cfg;
}

// Every BN gets non-trivial affine parameters and running statistics, so that an
// equivalence test would notice a BN that is skipped, misplaced or folded wrongly.
inline void randomise_batch_norms(torch::nn::Module& model, uint64_t seed) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(seed);
  for (auto& m : model.modules(/*include_self=*/false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm1dImpl>()) {
      bn->weight.uniform_(0.5, 1.5);
      bn->bias.normal_(0.0, 0.2);
      bn->running_mean.normal_(0.0, 0.2);
      bn->running_var.uniform_(0.5, 1.5);
    }
  }
}

// Copies every parameter and buffer of `from` into the same-named tensor of `to`;
// returns false when the names or shapes differ.
inline bool copy_state(const torch::nn::Module& from, torch::nn::Module& to) {
  torch::NoGradGuard no_grad;
  auto src_p = from.named_parameters();
  auto src_b = from.named_buffers();
  auto dst_p = to.named_parameters();
  auto dst_b = to.named_buffers();
  if (src_p.size() != dst_p.size() || src_b.size() != dst_b.size()) return false;
  for (auto& p : dst_p) {
    const torch::Tensor* s = src_p.find(p.key());
    if (!s || s->sizes() != p.value().sizes()) return false;
    p.value().copy_(*s);
  }
  for (auto& b : dst_b) {
    const torch::Tensor* s = src_b.find(b.key());
    if (!s || s->sizes() != b.value().sizes()) return false;
    b.value().copy_(*s);
  }
  return true;
}

// Gradients by parameter name after the last backward().
inline std::map<std::string, torch::Tensor> grads_by_name(const torch::nn::Module& m) {
  std::map<std::string, torch::Tensor> out;
  for (const auto& p : m.named_parameters()) out[p.key()] = p.value().grad().clone();
  return out;
}

// [B, T, J, 2] inputs in roughly the normalised-screen range.
inline torch::Tensor random_input(int64_t b, int64_t t, const ModelConfig& cfg, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::randn({b, t, cfg.joints.num_joints_in, 2}) * 0.5;
}

}  // namespace liftkit::models::test
