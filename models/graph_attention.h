// Frame-field graph attention, family "graph_attention": the single-frame (strided)
// VideoPose3D with, after each convolution layer named in attention_layers, a block that
// treats the T' frame-field features of one sample as graph nodes (docs/models.md):
//   Atten   = softmax_j(LeakyReLU(a . [h_i || h_j]))        a: [2C], learnable
//   M       = softmax_j(Atten (*) IntrinA)                 IntrinA: [T', T'], learnable
//   X'      = relu(M X)      X: [T', C], the layer's BN output; relu is the layer's own
// (attention only: M = Atten; intrinsic only: M = softmax_j(IntrinA); neither: no block).
// Registered names: VideoPose3D's (expand_conv, layers_conv, ..., shrink) plus
//   frame_attention.{k}.intrinsic [T'_k, T'_k], frame_attention.{k}.attention_vector [2C].
// Variant::Training: forward([B, R, J_in, 2]) -> [B, 1, J_out, 3].
// Variant::Dense: every window of R frames (stride 1) through the same network, in chunks
// of bounded size: forward([B, T, J_in, 2]) -> [B, T - R + 1, J_out, 3]; frame t equals the
// Training forward on input frames [t, t + R).
#pragma once

#include <cstdint>
#include <vector>

#include "models/model.h"
#include "models/temporal_model.h"

namespace liftkit::models {

// The block as a function of its inputs and parameters (undefined = term off; at least one
// of intrinsic / a must be defined): x [N, T', C], intrinsic [T', T'], a [2C] -> the mixing
// matrix [N, T', T'] (or [T', T'] for intrinsic alone), rows summing to 1.
torch::Tensor frame_field_mixing(const torch::Tensor& x, const torch::Tensor& intrinsic,
                                 const torch::Tensor& a, double negative_slope);

// The attention block over the T' frame fields of each sample.
class FrameFieldAttentionImpl : public torch::nn::Module {
 public:
  FrameFieldAttentionImpl(int64_t frames, int64_t channels, bool intrinsic, bool attention,
                          double negative_slope);
  // The mixing matrix M for x: [N, T', C] -> [N, T', T'] (rows sum to 1), or [T', T'] when
  // it does not depend on the data (intrinsic only).
  torch::Tensor mixing(const torch::Tensor& x);
  // x: [N, T', C] -> M X: [N, T', C] (the caller applies the layer's ReLU).
  torch::Tensor forward(const torch::Tensor& x);

  double negative_slope() const { return negative_slope_; }

  torch::Tensor intrinsic;         // [T', T'] (undefined when off)
  torch::Tensor attention_vector;  // [2C] = [a_left || a_right] (undefined when off)

 private:
  int64_t frames_, channels_;
  double negative_slope_;
};
TORCH_MODULE(FrameFieldAttention);

class GraphAttentionModelImpl : public TemporalModelBaseImpl {
 public:
  GraphAttentionModelImpl(const ModelConfig& cfg, Variant variant);
  torch::Tensor forward(torch::Tensor x) override;

  // The strided network on windows: [N, R, J_in, 2] -> [N, 1, J_out, 3].
  torch::Tensor forward_windows(const torch::Tensor& windows);
  // Windows per chunk in the Dense variant (bounds activation memory: ~C * R / w0 floats
  // per window; 1024 windows of the published model are ~40 MB).
  static constexpr int64_t kWindowChunk = 1024;

 private:
  // Layer i's BN output through the attention block when it has one, then ReLU + dropout.
  torch::Tensor bn_attend_relu(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn, int64_t layer,
                               int64_t frames, double p, bool train);
  Variant variant_;
  torch::nn::ModuleList frame_attention;
  std::vector<int64_t> block_of_layer_;  // layer -> index into frame_attention, or -1
};
TORCH_MODULE(GraphAttentionModel);

// The family-table entries for "graph_attention" (registry.cpp).
LiftingModel make_graph_attention_model(const ModelConfig& cfg, Variant variant);
// Per output frame, Training and Dense alike (the Dense variant runs a window per frame).
double graph_attention_flops_per_frame(const ModelConfig& cfg);

// LeakyReLU(a_left . h_i + a_right . h_j), the GAT score of every node pair.
// h: [N, V, C], a: [2C] -> [N, V, V]
torch::Tensor pair_attention_logits(const torch::Tensor& h, const torch::Tensor& a,
                                    double negative_slope);

}  // namespace liftkit::models
