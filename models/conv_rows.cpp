// Channels-last convolutions on rows [N, C] and BatchNorm folding (see layers.h).
#include "models/layers.h"

#include <ATen/autocast_mode.h>

#include <vector>

#include "models/precision.h"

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

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// The dtype autocast would run a matmul of `x` in: its lower precision when autocast is on
// for x's device and x is float, else x's own.
torch::ScalarType matmul_dtype(const torch::Tensor& x) {
  if (x.scalar_type() != torch::kFloat) return x.scalar_type();
  if (x.device().is_cpu()) return at::autocast::is_cpu_enabled() ? at::autocast::get_autocast_cpu_dtype() : x.scalar_type();
  return at::autocast::is_enabled() ? at::autocast::get_autocast_gpu_dtype() : x.scalar_type();
}

// See strided_conv_rows_with_residual. The GEMMs and their layouts are those of autograd's
// MmBackward for xs.mm(wt.t()): dxs = g.mm(wt), dwt = g.t().mm(xs) (wt.t() is column-major).
class StridedConvResidualFn : public torch::autograd::Function<StridedConvResidualFn> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               int64_t tap) {
    const int64_t n = x.size(0), c_in = x.size(1), c_out = weight.size(0), w = weight.size(2);
    const torch::ScalarType dtype = matmul_dtype(x), weight_dtype = matmul_dtype(weight);
    ScopedFullPrecision no_autocast;  // the casts autocast would make, made here
    const torch::Tensor xs = x.reshape({n / w, w * c_in}).to(dtype);
    const torch::Tensor wt = weight.permute({0, 2, 1}).reshape({c_out, w * c_in}).to(weight_dtype);
    const torch::Tensor conv = xs.mm(wt.t());
    const torch::Tensor residual = x.view({n / w, w, c_in}).select(1, tap).clone();
    ctx->save_for_backward({xs, wt});
    ctx->saved_data["tap"] = tap;
    ctx->saved_data["w"] = w;
    ctx->saved_data["x_dtype"] = static_cast<int64_t>(x.scalar_type());
    ctx->saved_data["weight_dtype"] = static_cast<int64_t>(weight.scalar_type());
    return {conv, residual};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &xs = saved[0], &wt = saved[1];
    const int64_t tap = ctx->saved_data["tap"].toInt(), w = ctx->saved_data["w"].toInt();
    const auto x_dtype = static_cast<torch::ScalarType>(ctx->saved_data["x_dtype"].toInt());
    const auto weight_dtype = static_cast<torch::ScalarType>(ctx->saved_data["weight_dtype"].toInt());
    const int64_t rows = xs.size(0), c_in = xs.size(1) / w, c_out = wt.size(0);
    const torch::Tensor& g = grads[0];
    const torch::Tensor& g_res = grads[1];
    torch::Tensor dxs, dweight;
    if (g.defined()) {
      const torch::Tensor gc = g.to(xs.scalar_type());
      dxs = gc.mm(wt).to(x_dtype);  // [N/W, W*C_in]
      dweight = gc.t().mm(xs).view({c_out, w, c_in}).permute({0, 2, 1}).to(weight_dtype);
    } else {
      dxs = torch::zeros({rows, w * c_in}, xs.options().dtype(x_dtype));
    }
    if (g_res.defined()) dxs.narrow(1, tap * c_in, c_in).add_(g_res);
    return {dxs.view({rows * w, c_in}), dweight, torch::Tensor()};
  }
};

}  // namespace

ConvAndResidual strided_conv_rows_with_residual(const torch::Tensor& x, const torch::Tensor& weight, int64_t tap) {
  check_conv_args("strided_conv_rows_with_residual", x, weight, torch::Tensor());
  const int64_t w = weight.size(2);
  TORCH_CHECK(x.size(0) % w == 0, "strided_conv_rows_with_residual: rows ", x.size(0), " not a multiple of width ", w);
  TORCH_CHECK(tap >= 0 && tap < w, "strided_conv_rows_with_residual: tap ", tap, " outside 0..", w - 1);
  TORCH_CHECK(x.is_contiguous(), "strided_conv_rows_with_residual: x must be contiguous");
  const variable_list out = StridedConvResidualFn::apply(x, weight, tap);
  return {out[0], out[1]};
}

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

torch::Tensor dilated_conv_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                int64_t dilation) {
  TORCH_CHECK(x.dim() == 4 && x.is_contiguous(), "dilated_conv_rows: x must be contiguous [B, T, R, C_in], got ",
              x.sizes());
  TORCH_CHECK(weight.dim() == 3 && weight.size(1) == x.size(3), "dilated_conv_rows: weight must be [C_out, ",
              x.size(3), ", W], got ", weight.sizes());
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)),
              "dilated_conv_rows: bias must be [", weight.size(0), "], got ", bias.sizes());
  const int64_t b = x.size(0), t = x.size(1), r = x.size(2), c_in = x.size(3), w = weight.size(2);
  const int64_t t_out = t - (w - 1) * dilation;
  TORCH_CHECK(dilation >= 1 && t_out >= 1, "dilated_conv_rows: ", t, " frames are too few for width ", w,
              " and dilation ", dilation);
  // Tap k's input rows are one contiguous block per sequence (frames k*d .. k*d + t_out - 1),
  // so each tap is one GEMM on a view, accumulated in place: no [rows, W, C_in] gather.
  std::vector<torch::Tensor> taps;
  for (int64_t k = 0; k < w; ++k) taps.push_back(weight.select(2, k).t());  // [C_in, C_out]
  std::vector<torch::Tensor> parts;
  for (int64_t i = 0; i < b; ++i) {
    const torch::Tensor xi = x.select(0, i);
    torch::Tensor acc;
    for (int64_t k = 0; k < w; ++k) {
      const torch::Tensor rows = xi.narrow(0, k * dilation, t_out).view({t_out * r, c_in});
      if (!acc.defined())
        acc = bias.defined() ? torch::addmm(bias, rows, taps[k]) : rows.mm(taps[k]);
      else  // in place, so not autocast: the later taps in the first one's dtype (bf16 under autocast)
        acc.addmm_(rows.to(acc.scalar_type()), taps[k].to(acc.scalar_type()));
    }
    parts.push_back(acc);
  }
  return b == 1 ? parts[0] : torch::cat(parts);  // [B * t_out * R, C_out]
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
