// GCNAttention: per-frame graph convolution over joints + temporal convolution (see
// gcn_attention.h). Both variants run on rows [B, T, J, C]; only the temporal conv's tap
// gathering differs (dilated shifted views vs strided groups).
#include "models/gcn_attention.h"

#include <fmt/format.h>

#include <cmath>

#include "core/error.h"
#include "models/graph_attention.h"
#include "models/layers.h"
#include "models/precision.h"

namespace liftkit::models {
namespace {

// Channel multipliers (x channels / 8) and temporal kernels of the published table.
constexpr int64_t kEighths[] = {1, 2, 4, 4, 8, 8, 8, 8};
constexpr int64_t kWidths[] = {3, 1, 3, 1, 3, 1, 1, 1};

// Training: BN statistics of the batch, fused with ReLU and dropout. Eval: BN folded into the
// conv weight and a bias, then ReLU. x: [N * w, C_in] rows in tap-major groups -> [N, C_out].
torch::Tensor conv_bn_relu_dropout_rows(const torch::Tensor& x, torch::nn::Conv1d& conv,
                                        torch::nn::BatchNorm1d& bn, double p, bool train) {
  if (train) return batch_norm_relu_dropout_rows(strided_conv_rows(x, conv->weight), bn, p, true);
  const BatchNormAffine a = batch_norm_affine(bn);
  return torch::relu(strided_conv_rows(x, fold_scale(conv->weight, a.scale), a.shift));
}

// z = x W^T per node: x [F, J, C_in] -> [F, J, C_out], through rows_matmul (oneDNN in
// fp32 on AVX-512 CPUs, layers.h).
torch::Tensor project_nodes(const torch::Tensor& x, const torch::Tensor& weight) {
  return rows_matmul(x.reshape({-1, x.size(-1)}), weight).view({x.size(0), x.size(1), -1});
}

}  // namespace

std::vector<GcnBlockSpec> gcn_blocks(const GcnAttentionOptions& o) {
  std::vector<GcnBlockSpec> out;
  int64_t in = 2, dilation = 1;
  for (size_t i = 0; i < std::size(kWidths); ++i) {
    const int64_t c = o.channels / 8 * kEighths[i];
    out.push_back({in, c, kWidths[i], dilation});
    dilation *= kWidths[i];
    in = c;
  }
  return out;
}

torch::Tensor skeleton_adjacency(const std::vector<int>& parents) {
  const int64_t j = static_cast<int64_t>(parents.size());
  torch::Tensor a = torch::eye(j);
  auto acc = a.accessor<float, 2>();
  for (int64_t i = 0; i < j; ++i) {
    const int p = parents[static_cast<size_t>(i)];
    if (p < 0) continue;
    LIFTKIT_ASSERT(p < j, fmt::format("parent {} of joint {} is outside 0..{}", p, i, j - 1));
    acc[i][p] = acc[p][i] = 1.0f;
  }
  return a;
}

GraphConvImpl::GraphConvImpl(int64_t in, int64_t out, const ModelConfig& cfg, bool modulated)
    : joints_(cfg.joints.num_joints_in),
      negative_slope_(cfg.get<GcnAttentionOptions>().negative_slope),
      attention_softmax_(cfg.get<GcnAttentionOptions>().attention_softmax) {
  const GcnAttentionOptions& o = cfg.get<GcnAttentionOptions>();
  // W as torch::nn::Linear initialises it (Kaiming uniform, a = sqrt(5)).
  weight = register_parameter("weight", torch::empty({out, in}));
  torch::nn::init::kaiming_uniform_(weight, std::sqrt(5.0));
  // IntrinA starts as intrinsic_init x I: with 17 joints mixed by one softmax, zero logits
  // would average every joint with all others in each of 8 blocks, and the joints' features
  // collapse to one (a tiny model then cannot even overfit); the diagonal keeps each joint
  // mostly itself at first, and training learns the links (docs/models.md).
  if (o.intrinsic)
    intrinsic = register_parameter("intrinsic", torch::eye(joints_) * o.intrinsic_init);
  if (o.attention) {
    const double bound = std::sqrt(2.0) * std::sqrt(6.0 / static_cast<double>(2 * out + 1));
    attention_vector =
        register_parameter("attention_vector", torch::empty({2 * out}).uniform_(-bound, bound));
  }
  if (o.skeleton) adjacency = register_buffer("adjacency", skeleton_adjacency(cfg.joints.parents));
  // gamma spread evenly over [-1, 1]: channels near -1 start as the neighbourhood minus the
  // joint (translation cancels, since M's rows sum to 1), near +1 as the joint plus it.
  if (o.self_term) self_weight = register_parameter("self_weight", torch::linspace(-1.0, 1.0, out));
  if (modulated) modulation = register_parameter("modulation", torch::ones({joints_, out}));
}

torch::Tensor graph_conv_mixing(const torch::Tensor& z_in, const torch::Tensor& intrinsic, const torch::Tensor& a,
                                const torch::Tensor& adjacency, double negative_slope, bool attention_softmax) {
  TORCH_CHECK(z_in.dim() == 3, "graph conv: expected z [F, J, C], got ", z_in.sizes());
  // bf16 runs: the logits and the softmax in float32 (models/precision.h).
  ScopedFullPrecision fp32;
  const torch::Tensor z = full_precision(z_in);
  const int64_t j = z.size(1);
  torch::Tensor logits;  // [F, J, J] or [J, J]
  auto add = [&](const torch::Tensor& t) { logits = logits.defined() ? logits + t : t; };
  if (a.defined()) {
    const torch::Tensor e = pair_attention_logits(z, a, negative_slope);
    add(attention_softmax ? torch::softmax(e, -1) : e);
  }
  if (intrinsic.defined()) add(intrinsic);
  if (adjacency.defined()) add(adjacency);
  if (!logits.defined()) logits = torch::zeros({j, j}, z.options());  // uniform
  return torch::softmax(logits, -1);
}

torch::Tensor graph_conv(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& intrinsic,
                         const torch::Tensor& a, const torch::Tensor& adjacency, double negative_slope,
                         const torch::Tensor& self_weight, const torch::Tensor& modulation,
                         bool attention_softmax) {
  const torch::Tensor z = project_nodes(x, weight);
  // CPU: logits, softmax and mixing per graph in one node (bf16 z is mixed in float32, as
  // graph_conv_mixing computes the logits); other devices: the same arithmetic in ATen ops.
  if (torch::Tensor out = graph_conv_fused(z, intrinsic, a, adjacency, negative_slope, attention_softmax, modulation,
                                           self_weight);
      out.defined())
    return out;
  return mix_nodes_scaled(graph_conv_mixing(z, intrinsic, a, adjacency, negative_slope, attention_softmax), z,
                          modulation, self_weight);
}

torch::Tensor GraphConvImpl::mixing(const torch::Tensor& z) {
  TORCH_CHECK(z.dim() == 3 && z.size(1) == joints_, "graph conv: expected [F, ", joints_,
              ", C], got ", z.sizes());
  return graph_conv_mixing(z, intrinsic, attention_vector, adjacency, negative_slope_, attention_softmax_);
}

torch::Tensor GraphConvImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == joints_ && x.size(2) == weight.size(1), "graph conv: expected [F, ",
              joints_, ", ", weight.size(1), "], got ", x.sizes());
  return graph_conv(x, weight, intrinsic, attention_vector, adjacency, negative_slope_, self_weight, modulation,
                    attention_softmax_);
}

torch::Tensor GraphConvImpl::forward_affine_relu(const torch::Tensor& x, const torch::Tensor& scale,
                                                 const torch::Tensor& shift) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == joints_ && x.size(2) == weight.size(1), "graph conv: expected [F, ",
              joints_, ", ", weight.size(1), "], got ", x.sizes());
  const torch::Tensor z = project_nodes(x, weight);
  return mix_nodes_scaled_affine_relu(mixing(z), z, modulation, self_weight, scale, shift);
}

GcnAttentionModelImpl::GcnAttentionModelImpl(const ModelConfig& cfg, Variant variant)
    : cfg_(cfg), opts_(cfg.get<GcnAttentionOptions>()), variant_(variant) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  blocks_ = gcn_blocks(opts_);
  graph_convs = register_module("graph_convs", torch::nn::ModuleList());
  graph_bn = register_module("graph_bn", torch::nn::ModuleList());
  temporal_convs = register_module("temporal_convs", torch::nn::ModuleList());
  temporal_bn = register_module("temporal_bn", torch::nn::ModuleList());
  auto bn = [](int64_t c) { return torch::nn::BatchNorm1d(torch::nn::BatchNorm1dOptions(c).momentum(0.1)); };
  for (size_t i = 0; i < blocks_.size(); ++i) {
    const GcnBlockSpec& b = blocks_[i];
    graph_convs->push_back(GraphConv(b.in, b.out, cfg, static_cast<int64_t>(i) < opts_.modulation_blocks));
    // joint_norm: one BN feature per (joint, channel), so the rows of a frame are [J * C].
    graph_bn->push_back(bn(opts_.joint_norm ? cfg.joints.num_joints_in * b.out : b.out));
    auto conv = torch::nn::Conv1dOptions(b.out, b.out, b.width).bias(false);
    temporal_convs->push_back(
        torch::nn::Conv1d(variant == Variant::Training ? conv.stride(b.width) : conv.dilation(b.dilation)));
    temporal_bn->push_back(bn(b.out));
    receptive_field_ *= b.width;
  }
  shrink = register_module("shrink", torch::nn::Linear(blocks_.back().out, 3));
}

TemporalGeometry GcnAttentionModelImpl::geometry() const { return TemporalGeometry::centred(receptive_field_); }

void GcnAttentionModelImpl::set_bn_momentum(double momentum) {
  for (auto* list : {&graph_bn, &temporal_bn})
    for (size_t i = 0; i < (*list)->size(); ++i)
      (*list)->at<torch::nn::BatchNorm1dImpl>(i).options.momentum(momentum);
}

torch::Tensor GcnAttentionModelImpl::forward(torch::Tensor x) {
  const int64_t J = cfg_.joints.num_joints_in;
  TORCH_CHECK(x.dim() == 4 && x.size(2) == J && x.size(3) == 2, "gcn_attention: input must be [B, T, ",
              J, ", 2], got ", x.sizes());
  TORCH_CHECK(x.size(1) >= receptive_field_, "gcn_attention: T = ", x.size(1),
              " frames is shorter than the receptive field R = ", receptive_field_);
  const bool strided = variant_ == Variant::Training;
  TORCH_CHECK(!strided || x.size(1) == receptive_field_,
              "gcn_attention (training variant): input must have exactly R = ", receptive_field_,
              " frames, got ", x.size(1));
  const bool train = is_training();
  // Evaluation without autograd: each BN folded into the op before it (the graph conv's BN
  // and ReLU into its output pass, the temporal BN into the conv weight) and the Dense
  // variant's dilated taps as accumulated GEMMs on views, not gathered (docs/models.md).
  const bool inference = !train && !torch::GradMode::is_enabled();
  const int64_t b = x.size(0);
  int64_t t = x.size(1);
  torch::Tensor h = x;  // [B, t, J, C_in]
  for (size_t i = 0; i < blocks_.size(); ++i) {
    const GcnBlockSpec& s = blocks_[i];
    auto& gconv = graph_convs->at<GraphConvImpl>(i);
    torch::nn::BatchNorm1d gbn(graph_bn->ptr<torch::nn::BatchNorm1dImpl>(i));
    torch::nn::BatchNorm1d tbn(temporal_bn->ptr<torch::nn::BatchNorm1dImpl>(i));
    torch::nn::Conv1d tconv(temporal_convs->ptr<torch::nn::Conv1dImpl>(i));
    // Graph conv over the joints of every frame, then BN + ReLU: rows [B*t*J, C_out]
    // (BN per joint: the same memory as rows [B*t, J*C_out]).
    torch::Tensor g;
    torch::Tensor taps;  // the temporal conv's input: [B, t_out, J, w, C] flattened to rows [B*t_out*J*w, C]
    if (inference) {
      const BatchNormAffine a = batch_norm_affine(gbn);
      g = gconv.forward_affine_relu(h.reshape({b * t, J, s.in}), opts_.joint_norm ? a.scale.view({J, s.out}) : a.scale,
                                    opts_.joint_norm ? a.shift.view({J, s.out}) : a.shift)
              .view({b * t * J, s.out});
    } else {
      g = gconv.forward(h.reshape({b * t, J, s.in}));
      g = opts_.joint_norm ? g.reshape({b * t, J * s.out}) : g.reshape({b * t * J, s.out});
      // The strided variant's taps straight from the BN (tap order: frames [B*t_out, w] of
      // J rows -> [B*t_out, J, w]), with no permuted copy either way.
      if (strided && s.width > 1)
        taps = batch_norm_relu_rows_taps(g, gbn, s.width, J, s.out);
      else
        g = batch_norm_relu_dropout_rows(g, gbn, 0.0, train).view({b * t * J, s.out});
    }
    if (inference && !strided && s.width > 1) {
      const BatchNormAffine a = batch_norm_affine(tbn);
      const int64_t t_out = t - (s.width - 1) * s.dilation;
      h = dilated_conv_rows(g.view({b, t, J, s.out}), fold_scale(tconv->weight, a.scale), a.shift, s.dilation)
              .relu_()
              .view({b, t_out, J, s.out});
      t = t_out;
      continue;
    }
    // Temporal conv: gather the w taps of each output frame as consecutive rows.
    int64_t t_out = t;
    if (s.width == 1) {
      taps = g;
    } else if (strided) {
      t_out = t / s.width;
      if (!taps.defined()) taps = g.view({b, t_out, s.width, J, s.out}).permute({0, 1, 3, 2, 4}).reshape({-1, s.out});
    } else {
      t_out = t - (s.width - 1) * s.dilation;
      const torch::Tensor g4 = g.view({b, t, J, s.out});
      std::vector<torch::Tensor> views;
      for (int64_t k = 0; k < s.width; ++k) views.push_back(g4.narrow(1, k * s.dilation, t_out));
      taps = torch::stack(views, 3).reshape({-1, s.out});  // [B, t_out, J, w, C]
    }
    const double p = static_cast<int64_t>(i) >= opts_.dropout_first_block ? opts_.dropout : 0.0;
    h = conv_bn_relu_dropout_rows(taps, tconv, tbn, p, train)
            .view({b, t_out, J, s.out});
    t = t_out;
  }
  LIFTKIT_ASSERT(t == x.size(1) - receptive_field_ + 1, "the blocks must shrink T by R - 1");
  return shrink(h);  // [B, T - R + 1, J, 3]
}

LiftingModel make_gcn_attention_model(const ModelConfig& cfg, Variant variant) {
  return LiftingModel(std::shared_ptr<LiftingModelImpl>(std::make_shared<GcnAttentionModelImpl>(cfg, variant)));
}

namespace {
double gcn_flops(const ModelConfig& cfg, bool training) {
  const auto blocks = gcn_blocks(cfg.get<GcnAttentionOptions>());
  const double j = static_cast<double>(cfg.joints.num_joints_in);
  double frames = 1;
  if (training)
    for (const auto& b : blocks) frames *= static_cast<double>(b.width);
  double flops = 0;
  for (const auto& b : blocks) {
    const double in = static_cast<double>(b.in), out = static_cast<double>(b.out);
    flops += frames * j * 2.0 * (in * out + j * out);  // X W, then M (X W)
    if (training) frames /= static_cast<double>(b.width);
    flops += frames * j * 2.0 * static_cast<double>(b.width) * out * out;  // temporal conv
  }
  return flops + j * 2.0 * 3.0 * static_cast<double>(blocks.back().out);
}
}  // namespace

double gcn_training_flops_per_frame(const ModelConfig& cfg) { return gcn_flops(cfg, true); }
double gcn_dense_flops_per_frame(const ModelConfig& cfg) { return gcn_flops(cfg, false); }

}  // namespace liftkit::models
