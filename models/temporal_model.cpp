// VideoPose3D temporal model: shared layers, the dense and the strided forward passes.
#include "models/temporal_model.h"

#include <fmt/format.h>

#include "core/error.h"
#include "models/layers.h"

namespace liftkit::models {

TemporalModelBaseImpl::TemporalModelBaseImpl(const ModelConfig& cfg, const VideoPose3DOptions& layers,
                                             bool strided)
    : cfg_(cfg), opts_(layers) {
  if (auto problem = find_config_problem(cfg)) raise_config_problem(*problem);
  const int64_t c = opts_.channels;
  const auto& fw = opts_.filter_widths;
  // Only the forward pass differs between the variants; the options are recorded so the
  // modules print what they compute.
  auto conv = [&](int64_t in, int64_t width, int64_t dilation) {
    auto o = torch::nn::Conv1dOptions(in, c, width).bias(false);
    return torch::nn::Conv1d(strided ? o.stride(width) : o.dilation(dilation));
  };
  auto bn = [&] { return torch::nn::BatchNorm1d(torch::nn::BatchNorm1dOptions(c).momentum(0.1)); };

  expand_conv = register_module("expand_conv", conv(2 * cfg.joints.num_joints_in, fw[0], 1));
  expand_bn = register_module("expand_bn", bn());
  layers_conv = register_module("layers_conv", torch::nn::ModuleList());
  layers_bn = register_module("layers_bn", torch::nn::ModuleList());
  receptive_field_ = fw[0];
  for (size_t i = 1; i < fw.size(); ++i) {
    Block b;
    b.width = fw[i];
    b.dilation = receptive_field_;
    b.pad = (fw[i] - 1) * b.dilation / 2;
    b.dense_shift = opts_.causal ? b.pad : 0;
    b.strided_shift = opts_.causal ? fw[i] / 2 : 0;
    b.conv = conv(c, fw[i], b.dilation);
    b.conv_1x1 = conv(c, 1, 1);
    b.bn = bn();
    b.bn_1x1 = bn();
    layers_conv->push_back(b.conv);
    layers_conv->push_back(b.conv_1x1);
    layers_bn->push_back(b.bn);
    layers_bn->push_back(b.bn_1x1);
    blocks_.push_back(b);
    receptive_field_ *= fw[i];
  }
  shrink = register_module(
      "shrink", torch::nn::Conv1d(torch::nn::Conv1dOptions(c, 3 * cfg.joints.num_joints_out, 1)));
}

TemporalGeometry TemporalModelBaseImpl::geometry() const {
  return opts_.causal ? TemporalGeometry{receptive_field_ - 1, 0} : TemporalGeometry::centred(receptive_field_);
}

void TemporalModelBaseImpl::set_bn_momentum(double momentum) {
  expand_bn->options.momentum(momentum);
  for (auto& b : blocks_) {
    b.bn->options.momentum(momentum);
    b.bn_1x1->options.momentum(momentum);
  }
}

void TemporalModelBaseImpl::check_input(const torch::Tensor& x) const {
  TORCH_CHECK(x.dim() == 4 && x.size(2) == cfg_.joints.num_joints_in && x.size(3) == 2,
              "temporal model: input must be [B, T, ", cfg_.joints.num_joints_in, ", 2], got ", x.sizes());
  TORCH_CHECK(x.size(1) >= receptive_field_, "temporal model: T = ", x.size(1),
              " frames is shorter than the receptive field R = ", receptive_field_);
}

// ---- Dense ------------------------------------------------------------------------

TemporalModelImpl::TemporalModelImpl(const ModelConfig& cfg)
    : TemporalModelBaseImpl(cfg, cfg.get<VideoPose3DOptions>(), /*strided=*/false) {}

torch::Tensor TemporalModelImpl::forward(torch::Tensor x) {
  check_input(x);
  return is_training() ? forward_reference(x) : forward_folded(x);
}

torch::Tensor TemporalModelImpl::forward_reference(const torch::Tensor& x) {
  check_input(x);
  const int64_t b = x.size(0), t = x.size(1);
  const double p = opts_.dropout;
  const bool train = is_training();
  torch::Tensor h = x.reshape({b, t, -1}).permute({0, 2, 1});  // [B, 2J, T]
  h = relu_dropout(expand_bn(expand_conv(h)), p, train);       // [B, C, T - w0 + 1]
  for (auto& blk : blocks_) {
    const int64_t t_out = h.size(2) - 2 * blk.pad;
    const torch::Tensor res = h.narrow(2, blk.pad + blk.dense_shift, t_out);
    h = relu_dropout(blk.bn(blk.conv(h)), p, train);
    h = res + relu_dropout(blk.bn_1x1(blk.conv_1x1(h)), p, train);  // [B, C, t_out]
  }
  h = shrink(h);  // [B, 3J, T - R + 1]
  return h.permute({0, 2, 1}).reshape({b, h.size(2), cfg_.joints.num_joints_out, 3});
}

// Eval mode: BN folded into each conv's weight and bias, so a layer is one conv1d
// (oneDNN, channels-first) and a ReLU; without autograd the ReLU and the residual add run
// in place. Measured on 2 cores, T = 10,000, widths 3,3,3, C = 1024, no grad: ~590 ms
// (~17,000 frames/s), against ~710 ms for the same layers as channels-last OpenBLAS
// matmuls over row-shifted views and ~610 ms for forward_reference.
torch::Tensor TemporalModelImpl::forward_folded(const torch::Tensor& x) {
  const int64_t b = x.size(0), t = x.size(1);
  const bool in_place = !torch::GradMode::is_enabled();
  auto conv_bn_relu = [&](const torch::Tensor& in, torch::nn::Conv1d& conv,
                          const torch::nn::BatchNorm1d& bn, int64_t dilation) {
    const BatchNormAffine a = batch_norm_affine(bn);
    torch::Tensor y = torch::conv1d(in, fold_scale(conv->weight, a.scale), a.shift,
                                    /*stride=*/at::IntArrayRef{1}, /*padding=*/at::IntArrayRef{0},
                                    /*dilation=*/at::IntArrayRef{dilation});
    return in_place ? y.relu_() : torch::relu(y);
  };

  torch::Tensor h = x.reshape({b, t, -1}).permute({0, 2, 1}).contiguous();  // [B, 2J, T]
  h = conv_bn_relu(h, expand_conv, expand_bn, 1);                           // [B, C, T - w0 + 1]
  for (auto& blk : blocks_) {
    const int64_t t_out = h.size(2) - 2 * blk.pad;
    const torch::Tensor res = h.narrow(2, blk.pad + blk.dense_shift, t_out);
    torch::Tensor y = conv_bn_relu(h, blk.conv, blk.bn, blk.dilation);
    y = conv_bn_relu(y, blk.conv_1x1, blk.bn_1x1, 1);  // [B, C, t_out]
    h = in_place ? y.add_(res) : y + res;
  }
  h = shrink(h);  // [B, 3J, T - R + 1]
  LIFTKIT_ASSERT(h.size(2) == t - receptive_field_ + 1, "dense layers must shrink T by R - 1");
  return h.permute({0, 2, 1}).reshape({b, h.size(2), cfg_.joints.num_joints_out, 3});
}

// ---- The strided stack ----------------------------------------------------------------

// Rows [B*T_i, C]: after a stride-w layer, row (b*T_i + j) holds output frame j of
// sequence b, and frames j*w .. j*w + w - 1 of the layer input are consecutive rows.
torch::Tensor TemporalModelBaseImpl::forward_strided(const torch::Tensor& x, const WideLayerFn& wide_layer) {
  check_input(x);
  const int64_t b = x.size(0);
  TORCH_CHECK(x.size(1) == receptive_field_,
              "temporal model (training variant): input must "
              "have exactly R = ",
              receptive_field_, " frames, got ", x.size(1));
  const double p = opts_.dropout;
  const bool train = is_training();
  int64_t frames = receptive_field_ / opts_.filter_widths[0];
  torch::Tensor h = x.reshape({b * x.size(1), 2 * cfg_.joints.num_joints_in});  // [B*R, 2J]
  h = wide_layer(strided_conv_rows(h, expand_conv->weight), expand_bn, 0, frames);  // [B*R/w0, C]
  for (size_t i = 0; i < blocks_.size(); ++i) {
    auto& blk = blocks_[i];
    const int64_t w = blk.width;
    frames /= w;
    // The residual is the centre (causal: last) frame of each group of w input frames; taken
    // with the conv, so that its gradient joins the conv's in place.
    const ConvAndResidual both = strided_conv_rows_with_residual(h, blk.conv->weight, w / 2 + blk.strided_shift);
    const torch::Tensor& res = both.residual;
    torch::Tensor y = wide_layer(both.conv, blk.bn, static_cast<int64_t>(i) + 1, frames);
    y = batch_norm_relu_dropout_rows(strided_conv_rows(y, blk.conv_1x1->weight), blk.bn_1x1, p,
                                     train);
    h = y + res;  // [rows / w, C]
  }
  LIFTKIT_ASSERT(h.size(0) == b, "strided layers must reduce R frames to one");
  const torch::Tensor y = strided_conv_rows(h, shrink->weight, shrink->bias);  // [B, 3J]
  return y.view({b, 1, cfg_.joints.num_joints_out, 3});
}

// ---- Strided (training) -------------------------------------------------------------

TemporalModelOptimized1fImpl::TemporalModelOptimized1fImpl(const ModelConfig& cfg)
    : TemporalModelBaseImpl(cfg, cfg.get<VideoPose3DOptions>(), /*strided=*/true) {}

torch::Tensor TemporalModelOptimized1fImpl::forward(torch::Tensor x) {
  const double p = opts_.dropout;
  const bool train = is_training();
  return forward_strided(x, [&](const torch::Tensor& rows, torch::nn::BatchNorm1d& bn, int64_t, int64_t) {
    return batch_norm_relu_dropout_rows(rows, bn, p, train);
  });
}

// ---- Family-table entries -----------------------------------------------------------

LiftingModel make_temporal_model(const ModelConfig& cfg, Variant variant) {
  // The holder takes a shared_ptr to the base exactly (a derived one would be forwarded
  // to the abstract base's constructor).
  std::shared_ptr<LiftingModelImpl> impl;
  if (variant == Variant::Dense)
    impl = std::make_shared<TemporalModelImpl>(cfg);
  else
    impl = std::make_shared<TemporalModelOptimized1fImpl>(cfg);
  return LiftingModel(impl);
}

namespace {
// Multiply-adds of one layer: frames x C_out x C_in x width.
struct LayerCost {
  double macs_per_frame;   // C_out * C_in * width
  double training_frames;  // output frames of this layer in the strided model
};

std::vector<LayerCost> layer_costs(const VideoPose3DOptions& o, const JointLayout& joints) {
  const auto& fw = o.filter_widths;
  const double c = static_cast<double>(o.channels);
  double r = 1;
  for (int64_t w : fw) r *= static_cast<double>(w);
  std::vector<LayerCost> out;
  double frames = r / static_cast<double>(fw[0]);
  out.push_back(
      {c * 2.0 * static_cast<double>(joints.num_joints_in) * static_cast<double>(fw[0]), frames});
  for (size_t i = 1; i < fw.size(); ++i) {
    frames /= static_cast<double>(fw[i]);
    out.push_back({c * c * static_cast<double>(fw[i]), frames});
    out.push_back({c * c, frames});
  }
  out.push_back({3.0 * static_cast<double>(joints.num_joints_out) * c, 1.0});
  return out;
}
}  // namespace

// Convolutions only: BN, ReLU, dropout and the residual add are O(C) per frame and are
// left out (under 0.3% of the total at C = 1024).
double temporal_flops_per_frame(const VideoPose3DOptions& layers, const JointLayout& joints,
                                bool training) {
  double flops = 0;
  for (const auto& l : layer_costs(layers, joints))
    flops += 2.0 * l.macs_per_frame * (training ? l.training_frames : 1.0);
  return flops;
}

double temporal_training_flops_per_frame(const ModelConfig& cfg) {
  return temporal_flops_per_frame(cfg.get<VideoPose3DOptions>(), cfg.joints, /*training=*/true);
}

double temporal_dense_flops_per_frame(const ModelConfig& cfg) {
  return temporal_flops_per_frame(cfg.get<VideoPose3DOptions>(), cfg.joints, /*training=*/false);
}

}  // namespace liftkit::models
