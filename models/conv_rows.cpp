// Channels-last convolutions on rows [N, C] and BatchNorm folding (see layers.h).
#include "models/layers.h"

namespace liftkit::models {

namespace {
void check_conv_args(const char* what, const torch::Tensor& x, const torch::Tensor& weight,
                     const torch::Tensor& bias) {
  TORCH_CHECK(x.dim() == 2, what, ": x must be [N, C_in], got ", x.sizes());
  TORCH_CHECK(weight.dim() == 3 && weight.size(1) == x.size(1), what, ": weight must be [C_out, ",
              x.size(1), ", W], got ", weight.sizes());
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)), what,
              ": bias must be [", weight.size(0), "], got ", bias.sizes());
}

// a @ b^T, plus bias broadcast over rows when defined.
torch::Tensor linear_rows(const torch::Tensor& a, const torch::Tensor& b,
                          const torch::Tensor& bias) {
  return bias.defined() ? torch::addmm(bias, a, b.t()) : a.mm(b.t());
}

}  // namespace

torch::Tensor strided_conv_rows(const torch::Tensor& x, const torch::Tensor& weight,
                                const torch::Tensor& bias) {
  check_conv_args("strided_conv_rows", x, weight, bias);
  const int64_t n = x.size(0), c_in = x.size(1), c_out = weight.size(0), w = weight.size(2);
  TORCH_CHECK(n % w == 0, "strided_conv_rows: rows ", n, " not a multiple of width ", w);
  // Row r of the reshaped x holds frames r*W .. r*W+W-1, tap-major: [W, C_in].
  const torch::Tensor xs = x.reshape({n / w, w * c_in});  // [N/W, W*C_in]
  const torch::Tensor wt = weight.permute({0, 2, 1}).reshape({c_out, w * c_in});
  return linear_rows(xs, wt, bias);  // [N/W, C_out]
}

BatchNormAffine batch_norm_affine(const torch::nn::BatchNorm1d& bn) {
  TORCH_CHECK(bn->running_mean.defined(), "batch_norm_affine: needs running statistics");
  torch::Tensor scale = torch::rsqrt(bn->running_var + bn->options.eps());
  if (bn->weight.defined()) scale = scale * bn->weight;
  torch::Tensor shift = -bn->running_mean * scale;
  if (bn->bias.defined()) shift = shift + bn->bias;
  return {scale, shift};
}

torch::Tensor fold_scale(const torch::Tensor& weight, const torch::Tensor& scale) {
  TORCH_CHECK(weight.dim() == 3 && scale.dim() == 1 && scale.size(0) == weight.size(0),
              "fold_scale: weight [C_out, C_in, W] and scale [C_out] expected, got ",
              weight.sizes(), " and ", scale.sizes());
  return weight * scale.view({-1, 1, 1});
}

}  // namespace liftkit::models
