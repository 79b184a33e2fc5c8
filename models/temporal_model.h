// VideoPose3D's temporal convolutional model (Pavllo et al., CVPR 2019), family
// "videopose3d", in two weight-interchangeable variants:
//   TemporalModel            (Variant::Dense)    dilated convs, any T >= R, for evaluation;
//   TemporalModelOptimized1f (Variant::Training) strided convs, T == R, one output frame.
// Both register exactly the same parameters and buffers (checkpoint / ONNX keys):
//   expand_conv.weight [C, 2*J_in, w0]        expand_bn.{weight,bias,running_*,...} [C]
//   layers_conv.{2i}.weight [C, C, w_{i+1}]   layers_conv.{2i+1}.weight [C, C, 1]
//   layers_bn.{2i}.*, layers_bn.{2i+1}.* [C]  shrink.weight [3*J_out, C, 1], shrink.bias
// With widths 3,3,3, 17 joints and C = 1024 that is 8,555,571 trainable parameters
// (R = 27); widths 3,3,3,3,3 give 16,952,371 (R = 243).
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "models/model.h"

namespace liftkit::models {

// The layers and their derived geometry, shared by both variants.
class TemporalModelBaseImpl : public LiftingModelImpl {
 public:
  TemporalGeometry geometry() const override;
  void set_bn_momentum(double momentum) override;
  const ModelConfig& config() const override { return cfg_; }

 protected:
  // strided: conv stride = kernel width (Training); otherwise dilation (Dense). `layers` are
  // the convolution stack's hyper-parameters: cfg's own for VideoPose3D, derived from them
  // for families built on it (graph_attention); config() returns cfg.
  TemporalModelBaseImpl(const ModelConfig& cfg, const VideoPose3DOptions& layers, bool strided);

  // One residual block: a W-wide conv then a 1x1 conv, each followed by BN/ReLU/dropout.
  struct Block {
    int64_t width;          // kernel width w_{i+1}
    int64_t dilation;       // w0 * ... * w_i (dense frames between taps)
    int64_t pad;            // (width - 1) * dilation / 2: frames lost at each end
    int64_t dense_shift;    // causal: residual from the right-most frames (= pad)
    int64_t strided_shift;  // the same in the strided layout: width / 2 when causal
    torch::nn::Conv1d conv{nullptr}, conv_1x1{nullptr};
    torch::nn::BatchNorm1d bn{nullptr}, bn_1x1{nullptr};
  };

  // x: [B, T, J_in, 2] with T >= R; throws a c10::Error naming the expected shape.
  void check_input(const torch::Tensor& x) const;

  // BN, ReLU and dropout of wide conv `layer`'s output rows [N * frames, C] (layer 0: the
  // expand conv; i: block i's wide conv), leaving `frames` frames per sample.
  using WideLayerFn = std::function<torch::Tensor(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                                  int64_t layer, int64_t frames)>;
  // The strided stack, channels-last: x [N, R, J_in, 2] -> [N, 1, J_out, 3]. The 1x1 convs
  // always use the fused BN + ReLU + dropout; the wide convs go through `wide_layer`.
  torch::Tensor forward_strided(const torch::Tensor& x, const WideLayerFn& wide_layer);

  ModelConfig cfg_;
  VideoPose3DOptions opts_;  // the convolution stack's hyper-parameters
  int64_t receptive_field_ = 1;
  torch::nn::Conv1d expand_conv{nullptr};
  torch::nn::BatchNorm1d expand_bn{nullptr};
  torch::nn::ModuleList layers_conv, layers_bn;
  torch::nn::Conv1d shrink{nullptr};
  std::vector<Block> blocks_;
};

// Dense: forward([B, T, J_in, 2]) -> [B, T - R + 1, J_out, 3] for any T >= R.
class TemporalModelImpl : public TemporalModelBaseImpl {
 public:
  explicit TemporalModelImpl(const ModelConfig& cfg);
  // Training mode runs forward_reference; eval mode runs forward_folded, with batch norm
  // folded into the conv weights (the same result within float rounding).
  torch::Tensor forward(torch::Tensor x) override;
  // ATen conv1d / batch_norm in [B, C, T] layout: the literal definition, kept as the
  // reference the fast path is tested and timed against.
  torch::Tensor forward_reference(const torch::Tensor& x);

 private:
  torch::Tensor forward_folded(const torch::Tensor& x);
};
TORCH_MODULE(TemporalModel);

// Training: forward([B, R, J_in, 2]) -> [B, 1, J_out, 3]. Channels-last throughout, so
// every conv is a free reshape plus one matrix product.
class TemporalModelOptimized1fImpl : public TemporalModelBaseImpl {
 public:
  explicit TemporalModelOptimized1fImpl(const ModelConfig& cfg);
  torch::Tensor forward(torch::Tensor x) override;
};
TORCH_MODULE(TemporalModelOptimized1f);

// The family-table entries for "videopose3d" (see registry.cpp and model.h).
LiftingModel make_temporal_model(const ModelConfig& cfg, Variant variant);
double temporal_training_flops_per_frame(const ModelConfig& cfg);
double temporal_dense_flops_per_frame(const ModelConfig& cfg);
// The convolutions' FLOPs per output frame of a stack with these hyper-parameters, for the
// strided (training) or the dense layout.
double temporal_flops_per_frame(const VideoPose3DOptions& layers, const JointLayout& joints,
                                bool training);

}  // namespace liftkit::models
