// GCNAttention, family "gcn_attention": every frame is a graph of the J joints (nodes) and
// bones (edges). Features are rows [B, T, J, C]; each block is
//   graph conv     X' = relu(BN(softmax_j(Atten + IntrinA + A) (m * X W) + gamma * X W))   (per frame)
//   temporal conv  kernel w over frames with VideoPose3D's dilation pattern, shared over
//                  joints, then BN, ReLU (dropout when configured)
// with A the skeleton's adjacency (self loops included, 0/1), IntrinA a learnable [J, J],
// Atten = softmax_j(LeakyReLU(a . [h_i || h_j])) on h = X W (attention_softmax; or the raw
// scores), m [J, C] a per-joint modulation of the messages (blocks < modulation_blocks, else
// ones); BN per joint (joint_norm, the default: J x C features) or shared over joints. No residual connections; a shared
// linear head maps each joint's C features to 3 coordinates. Block table (C = channels,
// published 512): widths C/8, C/4, C/2, C/2, C, C, C, C; temporal kernels 3,1,3,1,3,1,1,1
// (receptive field 27). 3,037,067 parameters at C = 512, J = 17 (2,908,171 with joint_norm,
// self_term and modulation off).
// Registered names: graph_convs.{i}.{weight [C_i, C_{i-1}], intrinsic [J, J],
// attention_vector [2 C_i], adjacency (buffer), self_weight [C_i] (gamma), modulation [J, C_i]},
// graph_bn.{i} [J C_i]
// (or [C_i]), temporal_convs.{i}.weight [C_i, C_i, w_i], temporal_bn.{i}, shrink.{weight [3, C], bias [3]}.
// Variant::Dense (dilated, any T >= 27) and Variant::Training (strided, T == 27) share them.
#pragma once

#include <cstdint>
#include <vector>

#include "models/model.h"

namespace liftkit::models {

struct GcnBlockSpec {
  int64_t in, out;  // channels
  int64_t width;    // temporal kernel
  int64_t dilation; // dense frames between taps: product of the earlier widths
};
// The block table for these options (2 input coordinates).
std::vector<GcnBlockSpec> gcn_blocks(const GcnAttentionOptions& options);

// The skeleton's adjacency with self loops: A_ij = 1 when i == j or one is the other's
// parent. parents: [J] (-1 for the root) -> [J, J] float.
torch::Tensor skeleton_adjacency(const std::vector<int>& parents);

// The graph convolution as a function (undefined tensors = terms off):
// x [F, J, C_in], weight [C_out, C_in], intrinsic / adjacency [J, J], a [2 C_out]
// -> softmax_j(Atten + IntrinA + A) (x W^T): [F, J, C_out] (uniform mixing with no term).
// self_weight: [C_out] gamma, or undefined: adds gamma * (x W^T) (the joint's own feature).
// modulation: [J, C_out] m, or undefined: the mixing multiplies m * (x W^T) (the messages);
// the attention scores and the self term use x W^T itself.
torch::Tensor graph_conv(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& intrinsic,
                         const torch::Tensor& a, const torch::Tensor& adjacency, double negative_slope,
                         const torch::Tensor& self_weight = {}, const torch::Tensor& modulation = {},
                         bool attention_softmax = false);
// attention_softmax: Atten = softmax_j(e) enters the logits instead of the raw scores e.
// Its mixing matrix for z = x W^T: [F, J, J], or [J, J] when it does not depend on the data.
torch::Tensor graph_conv_mixing(const torch::Tensor& z, const torch::Tensor& intrinsic, const torch::Tensor& a,
                                const torch::Tensor& adjacency, double negative_slope,
                                bool attention_softmax = false);

class GraphConvImpl : public torch::nn::Module {
 public:
  // modulated: the messages carry the per-joint modulation m (modulation_blocks).
  GraphConvImpl(int64_t in, int64_t out, const ModelConfig& cfg, bool modulated);
  // The mixing matrix for z = X W: [F, J, C_out] -> [F, J, J] (or [J, J] when it does not
  // depend on the data); rows sum to 1.
  torch::Tensor mixing(const torch::Tensor& z);
  // x: [F, J, C_in] (F frames) -> M (X W): [F, J, C_out] (BN and ReLU follow in the model).
  torch::Tensor forward(const torch::Tensor& x);
  // Inference only: relu(forward(x) * scale + shift) in one pass over the output (the
  // inference-mode BN that follows, as an affine map: scale, shift [J, C_out] or [C_out]).
  torch::Tensor forward_affine_relu(const torch::Tensor& x, const torch::Tensor& scale, const torch::Tensor& shift);

  torch::Tensor weight;            // [C_out, C_in]
  torch::Tensor intrinsic;         // [J, J] or undefined
  torch::Tensor attention_vector;  // [2 C_out] or undefined
  torch::Tensor adjacency;         // [J, J] buffer or undefined
  torch::Tensor self_weight;       // gamma [C_out] (self_term) or undefined
  torch::Tensor modulation;        // m [J, C_out] (modulation) or undefined

 private:
  int64_t joints_;
  double negative_slope_;
  bool attention_softmax_;
};
TORCH_MODULE(GraphConv);

class GcnAttentionModelImpl : public LiftingModelImpl {
 public:
  GcnAttentionModelImpl(const ModelConfig& cfg, Variant variant);
  torch::Tensor forward(torch::Tensor x) override;
  TemporalGeometry geometry() const override;
  void set_bn_momentum(double momentum) override;
  const ModelConfig& config() const override { return cfg_; }

 private:
  ModelConfig cfg_;
  GcnAttentionOptions opts_;
  Variant variant_;
  std::vector<GcnBlockSpec> blocks_;
  int64_t receptive_field_ = 1;
  torch::nn::ModuleList graph_convs, graph_bn, temporal_convs, temporal_bn;
  torch::nn::Linear shrink{nullptr};
};
TORCH_MODULE(GcnAttentionModel);

// The family-table entries for "gcn_attention" (registry.cpp).
LiftingModel make_gcn_attention_model(const ModelConfig& cfg, Variant variant);
double gcn_training_flops_per_frame(const ModelConfig& cfg);
double gcn_dense_flops_per_frame(const ModelConfig& cfg);

}  // namespace liftkit::models
