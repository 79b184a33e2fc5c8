// Frame-field graph attention on the strided VideoPose3D (see graph_attention.h).
#include "models/graph_attention.h"

#include <fmt/format.h>

#include <cmath>

#include "core/error.h"
#include "models/layers.h"
#include "models/precision.h"

namespace liftkit::models {
namespace {

VideoPose3DOptions conv_stack(const GraphAttentionOptions& o) {
  VideoPose3DOptions v;
  v.filter_widths = o.filter_widths;
  v.channels = o.channels;
  v.dropout = o.dropout;
  v.causal = false;
  return v;
}

// Frames per sample after layer i of the strided stack: R / (w_0 * ... * w_i).
std::vector<int64_t> frames_after_layers(const std::vector<int64_t>& widths) {
  int64_t frames = 1;
  for (int64_t w : widths) frames *= w;
  std::vector<int64_t> out;
  for (int64_t w : widths) out.push_back(frames /= w);
  return out;
}

bool has_block(const GraphAttentionOptions& o) { return o.intrinsic || o.attention; }

}  // namespace

torch::Tensor pair_attention_logits(const torch::Tensor& h, const torch::Tensor& a,
                                    double negative_slope) {
  TORCH_CHECK(h.dim() == 3 && a.dim() == 1 && a.size(0) == 2 * h.size(2),
              "pair_attention_logits: expected h [N, V, C] and a [2C], got ", h.sizes(), " and ",
              a.sizes());
  const torch::Tensor s = torch::matmul(h, a.view({2, h.size(2)}).t());  // [N, V, 2]
  // e_ij = a_left . h_i + a_right . h_j
  const torch::Tensor e = s.select(2, 0).unsqueeze(2) + s.select(2, 1).unsqueeze(1);  // [N, V, V]
  return torch::leaky_relu(e, negative_slope);
}

FrameFieldAttentionImpl::FrameFieldAttentionImpl(int64_t frames, int64_t channels, bool intrinsic,
                                                 bool attention, double negative_slope)
    : frames_(frames), channels_(channels), negative_slope_(negative_slope) {
  LIFTKIT_ASSERT(frames >= 2 && (intrinsic || attention), "an attention block needs T' >= 2 and a term");
  // IntrinA starts as the identity, the closest the softmax allows to "no mixing"; a as
  // GAT's Xavier-uniform (gain sqrt(2)) on a [2C, 1] matrix.
  if (intrinsic) this->intrinsic = register_parameter("intrinsic", torch::eye(frames));
  if (attention) {
    const double bound = std::sqrt(2.0) * std::sqrt(6.0 / static_cast<double>(2 * channels + 1));
    attention_vector =
        register_parameter("attention_vector", torch::empty({2 * channels}).uniform_(-bound, bound));
  }
}

torch::Tensor frame_field_mixing(const torch::Tensor& x_in, const torch::Tensor& intrinsic,
                                 const torch::Tensor& a, double negative_slope) {
  TORCH_CHECK(intrinsic.defined() || a.defined(), "frame-field attention: no term is on");
  // bf16 runs: the logits and the softmax in float32 (models/precision.h).
  ScopedFullPrecision fp32;
  const torch::Tensor x = full_precision(x_in);
  if (!a.defined()) return torch::softmax(intrinsic, -1);  // [T', T']
  torch::Tensor m = torch::softmax(pair_attention_logits(x, a, negative_slope), -1);  // Atten
  if (intrinsic.defined()) m = torch::softmax(m * intrinsic, -1);  // [N, T', T']
  return m;
}

torch::Tensor FrameFieldAttentionImpl::mixing(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == frames_ && x.size(2) == channels_,
              "frame-field attention: expected [N, ", frames_, ", ", channels_, "], got ", x.sizes());
  return frame_field_mixing(x, intrinsic, attention_vector, negative_slope_);
}

torch::Tensor FrameFieldAttentionImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == frames_ && x.size(2) == channels_,
              "frame-field attention: expected [N, ", frames_, ", ", channels_, "], got ", x.sizes());
  // CPU: scores, softmaxes and mixing per sample in one node; else the ATen ops.
  if (attention_vector.defined())
    if (torch::Tensor out = frame_field_attention_fused(x, intrinsic, attention_vector, negative_slope_); out.defined())
      return out;
  return mix_nodes(mixing(x), x);  // [N, T', C]
}

GraphAttentionModelImpl::GraphAttentionModelImpl(const ModelConfig& cfg, Variant variant)
    : TemporalModelBaseImpl(cfg, conv_stack(cfg.get<GraphAttentionOptions>()), /*strided=*/true),
      variant_(variant) {
  const GraphAttentionOptions& o = cfg.get<GraphAttentionOptions>();
  const std::vector<int64_t> frames = frames_after_layers(o.filter_widths);
  frame_attention = register_module("frame_attention", torch::nn::ModuleList());
  block_of_layer_.assign(o.filter_widths.size(), -1);
  if (has_block(o)) {
    for (int64_t layer : o.attention_layers) {
      block_of_layer_[static_cast<size_t>(layer)] = static_cast<int64_t>(frame_attention->size());
      frame_attention->push_back(FrameFieldAttention(frames[static_cast<size_t>(layer)], o.channels,
                                                     o.intrinsic, o.attention, o.negative_slope));
    }
  }
}

torch::Tensor GraphAttentionModelImpl::bn_attend_relu(const torch::Tensor& rows,
                                                      torch::nn::BatchNorm1d& bn, int64_t layer,
                                                      int64_t frames, double p, bool train) {
  const int64_t block = block_of_layer_[static_cast<size_t>(layer)];
  if (block < 0) return batch_norm_relu_dropout_rows(rows, bn, p, train);
  const int64_t c = opts_.channels;
  auto& attend = frame_attention->at<FrameFieldAttentionImpl>(static_cast<size_t>(block));
  // Training on the CPU: the layer as one node (layers.h); else the ops one by one.
  if (train && attend.attention_vector.defined())
    if (torch::Tensor out = frame_attention_bn_relu_dropout(rows, bn, attend.intrinsic, attend.attention_vector,
                                                            attend.negative_slope(), frames, p);
        out.defined())
      return out;
  const torch::Tensor mixed = attend.forward(batch_norm_rows(rows, bn).view({-1, frames, c}));  // [N, T', C]
  return relu_dropout(mixed.reshape({-1, c}), p, train);
}

torch::Tensor GraphAttentionModelImpl::forward_windows(const torch::Tensor& x) {
  const double p = opts_.dropout;
  const bool train = is_training();
  return forward_strided(x, [&](const torch::Tensor& rows, torch::nn::BatchNorm1d& bn, int64_t layer,
                                int64_t frames) { return bn_attend_relu(rows, bn, layer, frames, p, train); });
}

torch::Tensor GraphAttentionModelImpl::forward(torch::Tensor x) {
  check_input(x);
  const int64_t b = x.size(0), t = x.size(1), R = receptive_field_, J = cfg_.joints.num_joints_in;
  if (variant_ == Variant::Training) {
    TORCH_CHECK(t == R, "graph attention (training variant): input must have exactly R = ", R,
                " frames, got ", t);
    return forward_windows(x);  // [B, 1, J_out, 3]
  }
  // Dense: window k covers input frames [k, k + R). unfold gives [B, T-R+1, J, 2, R].
  const int64_t t_out = t - R + 1;
  const torch::Tensor windows = x.unfold(1, R, 1).permute({0, 1, 4, 2, 3});  // [B, T', R, J, 2]
  std::vector<torch::Tensor> parts;
  const int64_t total = b * t_out;
  const torch::Tensor flat = windows.reshape({total, R, J, 2});  // one copy: R x the input
  for (int64_t s = 0; s < total; s += kWindowChunk)
    parts.push_back(forward_windows(flat.narrow(0, s, std::min(kWindowChunk, total - s))));
  return torch::cat(parts).view({b, t_out, cfg_.joints.num_joints_out, 3});
}

LiftingModel make_graph_attention_model(const ModelConfig& cfg, Variant variant) {
  return LiftingModel(std::shared_ptr<LiftingModelImpl>(std::make_shared<GraphAttentionModelImpl>(cfg, variant)));
}

double graph_attention_flops_per_frame(const ModelConfig& cfg) {
  const GraphAttentionOptions& o = cfg.get<GraphAttentionOptions>();
  double flops = temporal_flops_per_frame(conv_stack(o), cfg.joints, /*training=*/true);
  if (!has_block(o)) return flops;
  const std::vector<int64_t> frames = frames_after_layers(o.filter_widths);
  const double c = static_cast<double>(o.channels);
  for (int64_t layer : o.attention_layers) {
    const double tf = static_cast<double>(frames[static_cast<size_t>(layer)]);
    flops += 2.0 * tf * tf * c;                 // M X
    if (o.attention) flops += 2.0 * 2.0 * tf * c;  // the two score projections
  }
  return flops;
}

}  // namespace liftkit::models
