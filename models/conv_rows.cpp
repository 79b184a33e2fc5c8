// Channels-last convolutions on rows [N, C] and BatchNorm folding (see layers.h).
#include "models/layers.h"

#include <ATen/Parallel.h>
#include <ATen/autocast_mode.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>
#include <vector>

#include "core/error.h"
#include "models/mask_hash.h"
#include "models/precision.h"
#include "models/simd16.h"

namespace liftkit::models {

using namespace detail;

namespace {
void check_conv_args(const char* what, const torch::Tensor& x, const torch::Tensor& weight,
                     const torch::Tensor& bias) {
  TORCH_CHECK(x.dim() == 2, what, ": x must be [N, C_in], got ", x.sizes());
  TORCH_CHECK(weight.dim() == 3 && weight.size(1) == x.size(1), what, ": weight must be [C_out, ",
              x.size(1), ", W], got ", weight.sizes());
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)), what,
              ": bias must be [", weight.size(0), "], got ", bias.sizes());
}

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// Rows [M, C] (contiguous) as the pixels of `images` channels-last [images, C, 1, M / images]
// images: a view (M % images == 0).
torch::Tensor as_pixels(const torch::Tensor& rows, int64_t images = 1) {
  return rows.view({images, 1, rows.size(0) / images, rows.size(1)}).permute({0, 3, 1, 2});
}

// Elements per thread of the weight copies below: the small models' weights (~50,000
// elements, ~10 us to copy) stay on one thread.
constexpr int64_t kCopyGrain = 4 * kGrain;

// ---- Tap-major weights ----------------------------------------------------------
// The strided conv multiplies rows [N/W, W*C_in] (a group's W frames one after another) by
// its weight [C_out, C_in, W] reordered tap-major, [C_out, W, C_in], and the weight gradient
// comes back tap-major. ATen makes these as permuted copies with the W = 3 taps as the inner
// loop, and casts to bf16 (autocast) or back to float in a second pass; AccumulateGrad then
// copies the permuted gradient again to the weight's layout. For a [1024, 1024, 3] weight (a
// throwaway timing, 2 threads, medians of 30, ms): the weight tap-major 0.51 (with the bf16
// cast 0.63), its gradient back 0.56 (from bf16 0.75); here 0.43 (0.39) and 0.40 (0.29), in
// one pass each, the gradient made in the weight's layout so that AccumulateGrad keeps it;
// a plain copy of the same 12 MB takes 0.15. The bf16 rounding is ATen's (to_bf16), so the
// values are the same bits.

// Channel j's w taps of one row ir -> o: [C, W] -> [W, C] (ToTaps) or [W, C] -> [C, W],
// storage S -> D.
template <typename S, typename D, bool ToTaps>
__attribute__((always_inline)) inline void move_channel_taps(const S* ir, D* o, int64_t j, int64_t c, int64_t w) {
  for (int64_t k = 0; k < w; ++k) {
    if constexpr (ToTaps)
      o[k * c + j] = store<D>(load(ir[j * w + k]));
    else
      o[j * w + k] = store<D>(load(ir[k * c + j]));
  }
}
// Rows r0..r1 of R rows of C * W elements, channel by channel. W > 0 a compile-time width
// (the taps' loop unrolled), 0 the run-time w. GCC leaves these interleaved accesses
// scalar; W = 3 has a vector version below.
template <typename S, typename D, bool ToTaps, int64_t W>
__attribute__((always_inline)) inline void move_taps_w(const S* in, D* out, int64_t r0, int64_t r1, int64_t c,
                                                       int64_t w_any) {
  const int64_t w = W > 0 ? W : w_any;
  for (int64_t r = r0; r < r1; ++r)
    for (int64_t j = 0; j < c; ++j) move_channel_taps<S, D, ToTaps>(in + r * c * w, out + r * c * w, j, c, w);
}
// W = 3 (every shipped config's width) in 16-lane vectors: 16 channels' 48 interleaved
// elements [16, 3] are three vectors, and each of the 3 planes [3, 16] is two two-source
// shuffles of them (and back). bf16 converts in the vectors, rounding as to_bf16.
typedef Simd16<float>::V VF;
typedef Simd16<float>::M VI;
typedef uint32_t VU __attribute__((vector_size(64)));
typedef uint16_t VH __attribute__((vector_size(32), aligned(2), may_alias));
// (Out parameters, not return values: a function returning a 64-byte vector changes the ABI
// in the builds without AVX-512, which -Wpsabi reports.) The bf16 rounding is to_bf16's
// (mask_hash.h) written on 16 lanes: to_bf16 called per lane compiled to slower code, the
// bf16 copies 0.21 -> 0.38 ms (to_taps) and 0.15 -> 0.30 ms (from_taps) for [1024, 1024, 3].
template <typename S>
__attribute__((always_inline)) inline void load16(const S* p, VF& v) {
  if constexpr (std::is_same_v<S, float>) {
    v = *reinterpret_cast<const VF*>(p);
  } else {
    const VU u = __builtin_convertvector(*reinterpret_cast<const VH*>(p), VU) << 16;
    std::memcpy(&v, &u, sizeof v);
  }
}
template <typename D>
__attribute__((always_inline)) inline void store16(D* p, const VF& v) {
  if constexpr (std::is_same_v<D, float>) {
    *reinterpret_cast<VF*>(p) = v;
  } else {
    VU u;
    std::memcpy(&u, &v, sizeof u);
    const VU rounded = (u + 0x7FFFu + ((u >> 16) & 1u)) >> 16;
    const VU bits = (u & 0x7FFFFFFFu) > 0x7F800000u ? ((u >> 16) | 0x40u) : rounded;
    *reinterpret_cast<VH*>(p) = __builtin_convertvector(bits, VH);
  }
}
template <typename S, typename D, bool ToTaps>
__attribute__((always_inline)) inline void move_taps3(const S* in, D* out, int64_t r0, int64_t r1, int64_t c) {
  // Element e of the 48 interleaved ones is channel e / 3, tap e % 3. To planes: plane k's
  // lane l is e = 3 l + k, from the first two vectors (e < 32) or the third. To interleaved:
  // output vector m's lane l is e = 16 m + l, plane e % 3, lane e / 3.
  VI first[3], second[3];
  for (int q = 0; q < 3; ++q) {
    for (int l = 0; l < 16; ++l) {
      if (ToTaps) {
        const int e = 3 * l + q;
        first[q][l] = e < 32 ? e : 0;
        second[q][l] = e < 32 ? l : 16 + e - 32;
      } else {
        const int e = 16 * q + l, plane = e % 3, lane = e / 3;
        first[q][l] = plane == 0 ? lane : plane == 1 ? 16 + lane : 0;
        second[q][l] = plane == 2 ? 16 + lane : l;
      }
    }
  }
  for (int64_t r = r0; r < r1; ++r) {
    const S* ir = in + r * c * 3;
    D* o = out + r * c * 3;
    int64_t j = 0;
    for (; j + 16 <= c; j += 16) {
      VF v[3];
      for (int q = 0; q < 3; ++q) load16(ToTaps ? ir + 3 * j + 16 * q : ir + q * c + j, v[q]);
      for (int q = 0; q < 3; ++q) {
        const VF mixed = __builtin_shuffle(__builtin_shuffle(v[0], v[1], first[q]), v[2], second[q]);
        store16(ToTaps ? o + q * c + j : o + 3 * j + 16 * q, mixed);
      }
    }
    for (; j < c; ++j) move_channel_taps<S, D, ToTaps>(ir, o, j, c, 3);  // the channels after the last 16
  }
}

template <typename S, typename D, bool ToTaps>
__attribute__((always_inline)) inline void move_taps(const S* in, D* out, int64_t r0, int64_t r1, int64_t c,
                                                     int64_t w) {
  switch (w) {
    case 2: return move_taps_w<S, D, ToTaps, 2>(in, out, r0, r1, c, w);
    case 3:
      if constexpr (!std::is_same_v<S, double>) return move_taps3<S, D, ToTaps>(in, out, r0, r1, c);
      return move_taps_w<S, D, ToTaps, 3>(in, out, r0, r1, c, w);
    case 5: return move_taps_w<S, D, ToTaps, 5>(in, out, r0, r1, c, w);
    default: return move_taps_w<S, D, ToTaps, 0>(in, out, r0, r1, c, w);
  }
}

// The cloned instances: weights to the GEMM's operand (float, or bf16 under autocast) and
// gradients back (float or bf16 in, float out).
LIFTKIT_SIMD_CLONES void to_taps_ff(const float* in, float* out, int64_t r0, int64_t r1, int64_t c, int64_t w) {
  move_taps<float, float, true>(in, out, r0, r1, c, w);
}
LIFTKIT_SIMD_CLONES void to_taps_fb(const float* in, Bf16Bits* out, int64_t r0, int64_t r1, int64_t c, int64_t w) {
  move_taps<float, Bf16Bits, true>(in, out, r0, r1, c, w);
}
LIFTKIT_SIMD_CLONES void from_taps_ff(const float* in, float* out, int64_t r0, int64_t r1, int64_t c, int64_t w) {
  move_taps<float, float, false>(in, out, r0, r1, c, w);
}
LIFTKIT_SIMD_CLONES void from_taps_bf(const Bf16Bits* in, float* out, int64_t r0, int64_t r1, int64_t c,
                                      int64_t w) {
  move_taps<Bf16Bits, float, false>(in, out, r0, r1, c, w);
}

// double (tests): the plain template.
template <bool ToTaps>
void move_taps_d(const double* in, double* out, int64_t r0, int64_t r1, int64_t c, int64_t w) {
  move_taps<double, double, ToTaps>(in, out, r0, r1, c, w);
}

// in [R, ...] (R * c * w elements) -> a new [R, c * w] of `dtype` by kernel(in, out, r0, r1,
// c, w), the rows split across threads (copies: the same bits at any thread count).
template <typename S, typename D, typename Kernel>
torch::Tensor move_rows(const torch::Tensor& in, int64_t c, int64_t w, torch::ScalarType dtype, const Kernel& kernel) {
  const torch::Tensor src = in.contiguous();
  const int64_t rows = src.size(0);
  torch::Tensor out = torch::empty({rows, c * w}, src.options().dtype(dtype));
  const S* ip = data_as<S>(src);
  D* op = data_as<D>(out);
  at::parallel_for(0, rows, std::max<int64_t>(1, kCopyGrain / std::max<int64_t>(1, c * w)),
                   [&](int64_t r0, int64_t r1) { kernel(ip, op, r0, r1, c, w); });
  return out;
}

// weight [C_out, C_in, W] -> [C_out, W * C_in] (tap-major), a new tensor of `dtype`.
torch::Tensor tap_major_weight(const torch::Tensor& weight, torch::ScalarType dtype) {
  const int64_t c_out = weight.size(0), c_in = weight.size(1), w = weight.size(2);
  const torch::ScalarType from = weight.scalar_type();
  if (weight.device().is_cpu() && from == torch::kFloat && dtype == torch::kFloat)
    return move_rows<float, float>(weight, c_in, w, dtype, to_taps_ff);
  if (weight.device().is_cpu() && from == torch::kFloat && dtype == torch::kBFloat16)
    return move_rows<float, Bf16Bits>(weight, c_in, w, dtype, to_taps_fb);
  if (weight.device().is_cpu() && from == torch::kDouble && dtype == torch::kDouble)
    return move_rows<double, double>(weight, c_in, w, dtype, move_taps_d<true>);
  return weight.permute({0, 2, 1}).reshape({c_out, w * c_in}).to(dtype);
}

// A tap-major weight gradient g [C_out, W * C_in] -> [C_out, C_in, W] of `dtype`.
torch::Tensor conv_layout_grad(const torch::Tensor& g, int64_t w, torch::ScalarType dtype) {
  const int64_t c_out = g.size(0), c_in = g.size(1) / w;
  const torch::ScalarType from = g.scalar_type();
  torch::Tensor out;
  if (g.device().is_cpu() && from == torch::kFloat && dtype == torch::kFloat)
    out = move_rows<float, float>(g, c_in, w, dtype, from_taps_ff);
  else if (g.device().is_cpu() && from == torch::kBFloat16 && dtype == torch::kFloat)
    out = move_rows<Bf16Bits, float>(g, c_in, w, dtype, from_taps_bf);
  else if (g.device().is_cpu() && from == torch::kDouble && dtype == torch::kDouble)
    out = move_rows<double, double>(g, c_in, w, dtype, move_taps_d<false>);
  else
    return g.reshape({c_out, w, c_in}).permute({0, 2, 1}).to(dtype).contiguous();
  return out.view({c_out, c_in, w});
}

// strided_conv_rows' weight as one node: tap_major_weight forward, conv_layout_grad backward.
class TapMajorWeightFn : public torch::autograd::Function<TapMajorWeightFn> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& weight) {
    ctx->saved_data["w"] = weight.size(2);
    ctx->saved_data["dtype"] = static_cast<int64_t>(weight.scalar_type());
    return tap_major_weight(weight, weight.scalar_type());
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto dtype = static_cast<torch::ScalarType>(ctx->saved_data["dtype"].toInt());
    return {conv_layout_grad(grads[0], ctx->saved_data["w"].toInt(), dtype)};
  }
};

// ---- Transposed weights -------------------------------------------------------------
// The input gradient's copy of w^T (onednn_grad_input): ATen's w.t().contiguous() reads
// w one element per row in its inner loop, 1.88 ms for a [1024, 3072] float against 0.15
// ms for a plain copy (2 threads). This moves 16 x 16 tiles through registers
// (transpose16), the edges one element at a time.
constexpr int64_t kTile = 16;
// Output rows j0..j1 (w's columns; j0 a multiple of 16) of w^T for w [n, k].
LIFTKIT_SIMD_CLONES void transpose_rows_f(const float* in, float* out, int64_t n, int64_t k, int64_t j0,
                                          int64_t j1) {
  typedef Simd16<float>::V V;
  for (int64_t jt = j0; jt < j1; jt += kTile) {
    const int64_t je = std::min(jt + kTile, j1);
    int64_t it = 0;
    if (je - jt == kTile) {
      for (; it + kTile <= n; it += kTile) {
        V x[kTile];
        for (int64_t r = 0; r < kTile; ++r) x[r] = *reinterpret_cast<const V*>(in + (it + r) * k + jt);
        transpose16<float>(x);
        for (int64_t r = 0; r < kTile; ++r) *reinterpret_cast<V*>(out + (jt + r) * n + it) = x[r];
      }
    }
    for (int64_t j = jt; j < je; ++j)
      for (int64_t i = it; i < n; ++i) out[j * n + i] = in[i * k + j];
  }
}

// x [M, K] @ w^T (w [N, K]) through oneDNN: x's rows as pixels (as_pixels) and w as a 1x1
// kernel. The output is channels-last too, so the result is a view of it: no copies either
// side.
torch::Tensor onednn_mm_t(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias) {
  const int64_t m = x.size(0), k = x.size(1), n = w.size(0);
  const torch::Tensor y = at::conv2d(as_pixels(x), w.view({n, k, 1, 1}), bias);
  return y.permute({0, 2, 3, 1}).reshape({m, n});
}

// The weight gradient g^T x ([N, K]) of onednn_mm_t(x, w), in one of two oneDNN forms
// (detail::grad_weight_as_forward says which):
// - oneDNN's 1x1 convolution backward-weights on the same channels-last views;
// - a forward 1x1 convolution that reduces over the rows: x as a plain (NCHW) [1, M, 1, K]
//   image, its M rows the channels and its K columns the pixels, with g^T [N, M] as the
//   kernel; the plain output [1, N, 1, K] is dW. It costs a copy of g^T, and saves the
//   channels-last copy of dW that ATen's backward-weights makes.
// Measured on these layers' shapes (python3-torch, the same libraries, 2 threads, page faults
// ruled out): backward-weights 286-329 GFLOP/s against OpenBLAS's 166-221, K = 102 to 3072
// (an earlier rule kept K = 3072 on OpenBLAS; its measurement had counted the page faults of
// a 38 MB output allocated afresh on every call); the forward form 1.04-1.48x as fast again
// where K >= 2048 and N >= 512 (M = 3072, K = 3072, N = 1024: 60.6 -> 50.0 ms), about even
// at K = 1024, and 0.66-0.79x as fast at K = 512 or N = 51.
// Backward-weights sees the rows as one image, or for few channels and many rows as several
// (detail::grad_weight_images): GCNAttention's M = 156,672 rows at K = 192, N = 64 ran at
// 182 GFLOP/s as one image and 346 as 1,024 of 153 rows; K = 128, N = 128 at 272 -> 389.
torch::Tensor onednn_grad_weight(const torch::Tensor& g, const torch::Tensor& x, const torch::Tensor& w) {
  const int64_t m = x.size(0), k = x.size(1), n = g.size(1);
  if (detail::grad_weight_as_forward(m, k, n))
    return at::conv2d(x.view({1, m, 1, k}), g.t().contiguous().view({n, m, 1, 1})).view({n, k});
  const int64_t images = detail::grad_weight_images(m, k, n);
  const auto grads = at::convolution_backward(as_pixels(g, images), as_pixels(x, images), w.view({n, k, 1, 1}),
                                              c10::nullopt, {1, 1}, {0, 0}, {1, 1}, false, {0, 0}, 1,
                                              {false, true, false});
  return std::get<1>(grads).reshape({n, k});
}

// The input gradient g w ([M, K]) of onednn_mm_t(x, w), in one of two oneDNN forms
// (detail::grad_input_as_plain says which):
// - a 1x1 convolution of g's rows (channels-last pixels) with w^T (a copy of w^T);
// - a 1x1 convolution of w as a plain [1, N, 1, K] image (its N rows the channels, its K
//   columns the pixels) with g [M, N] as the kernel: the plain output [1, M, 1, K] is dX,
//   and neither operand is copied. Measured (as above): 1.07-1.64x as fast for M <= 1024
//   with N >= 1024, and for M <= 512 with N >= 512; 0.9-1.0x for larger M, 0.6x at N = 51.
torch::Tensor onednn_grad_input(const torch::Tensor& g, const torch::Tensor& w) {
  const int64_t m = g.size(0), n = w.size(0), k = w.size(1);
  if (detail::grad_input_as_plain(m, k, n))
    return at::conv2d(w.view({1, n, 1, k}), g.contiguous().view({m, n, 1, 1})).view({m, k});
  return onednn_mm_t(g.contiguous(), detail::transposed(w), {});
}

// rows_matmul's node: the forward and both gradients through oneDNN.
class OnednnRowsMatmulFn : public torch::autograd::Function<OnednnRowsMatmulFn> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& w,
                               const torch::Tensor& bias) {
    // bias: empty ([0]) when absent (autograd's inputs may not be undefined).
    ctx->save_for_backward({x, w});
    ctx->saved_data["bias"] = bias.numel() > 0;
    return onednn_mm_t(x, w, bias.numel() > 0 ? bias : torch::Tensor());
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &w = saved[1];
    const torch::Tensor g = grads[0].contiguous();
    torch::Tensor dx, dw, db;
    if (ctx->needs_input_grad(0)) dx = onednn_grad_input(g, w);
    if (ctx->needs_input_grad(1)) dw = onednn_grad_weight(g, x, w);
    if (ctx->saved_data["bias"].toBool() && ctx->needs_input_grad(2)) db = g.sum(0);
    return {dx, dw, db};
  }
};

// How training's fp32 GEMMs run on the CPU (rows_matmul): oneDNN where the CPU has AVX-512
// (measured there: 380-446 GFLOP/s on these layers' shapes against OpenBLAS's 206-223),
// OpenBLAS elsewhere (on an AVX2 Zen 3 both libraries ran at 135-173). LIFTKIT_CPU_GEMM=
// openblas|onednn overrides the choice (for comparing the two on one machine).
bool onednn_for_fp32() {
  static const bool use = [] {
    const std::optional<bool> forced = detail::cpu_gemm_override(std::getenv("LIFTKIT_CPU_GEMM"));
    if (forced == false || !at::hasMKLDNN()) return false;
    if (forced == true) return true;
#if defined(__x86_64__) && defined(__GNUC__)
    return __builtin_cpu_supports("avx512f") != 0;
#else
    return false;
#endif
  }();
  return use;
}

// The dtype autocast would run a matmul of `x` in: its lower precision when autocast is on
// for x's device and x is float, else x's own.
torch::ScalarType matmul_dtype(const torch::Tensor& x) {
  if (x.scalar_type() != torch::kFloat) return x.scalar_type();
  if (x.device().is_cpu()) return at::autocast::is_cpu_enabled() ? at::autocast::get_autocast_cpu_dtype() : x.scalar_type();
  return at::autocast::is_enabled() ? at::autocast::get_autocast_gpu_dtype() : x.scalar_type();
}

// Whether a matmul of `x` that runs in x_dtype, with a weight in w_dtype, takes the oneDNN
// route: fp32 both, on the CPU, where onednn_for_fp32 says so.
bool takes_onednn(const torch::Tensor& x, torch::ScalarType x_dtype, torch::ScalarType w_dtype) {
  return x.device().is_cpu() && x_dtype == torch::kFloat && w_dtype == torch::kFloat && onednn_for_fp32();
}

// See strided_conv_rows_with_residual. The GEMMs and their layouts are those of autograd's
// MmBackward for xs.mm(wt.t()): dxs = g.mm(wt), dwt = g.t().mm(xs) (wt.t() is column-major).
class StridedConvResidualFn : public torch::autograd::Function<StridedConvResidualFn> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               int64_t tap) {
    const int64_t n = x.size(0), c_in = x.size(1), w = weight.size(2);
    const torch::ScalarType dtype = matmul_dtype(x), weight_dtype = matmul_dtype(weight);
    ScopedFullPrecision no_autocast;  // the casts autocast would make, made here
    const torch::Tensor xs = x.reshape({n / w, w * c_in}).to(dtype);
    const torch::Tensor wt = tap_major_weight(weight, weight_dtype);  // [C_out, W*C_in]
    const bool onednn = takes_onednn(x, dtype, weight_dtype);
    const torch::Tensor conv = onednn ? onednn_mm_t(xs, wt, {}) : xs.mm(wt.t());
    ctx->saved_data["onednn"] = onednn;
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
    const int64_t rows = xs.size(0), c_in = xs.size(1) / w;
    const torch::Tensor& g = grads[0];
    const torch::Tensor& g_res = grads[1];
    torch::Tensor dxs, dweight;
    if (g.defined()) {
      const torch::Tensor gc = g.to(xs.scalar_type());
      const bool onednn = ctx->saved_data["onednn"].toBool();
      dxs = (onednn ? onednn_grad_input(gc, wt) : gc.mm(wt)).to(x_dtype);  // [N/W, W*C_in]
      // The weight gradient in the weight's layout (a copy AccumulateGrad keeps as it is).
      dweight = conv_layout_grad(onednn ? onednn_grad_weight(gc.contiguous(), xs, wt) : gc.t().mm(xs), w,
                                 weight_dtype);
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

bool detail::grad_weight_as_forward(int64_t /*m*/, int64_t k, int64_t n) {
  return k >= 2048 && n >= 512;
}

bool detail::grad_input_as_plain(int64_t m, int64_t /*k*/, int64_t n) {
  return (n >= 1024 && m <= 1024) || (n >= 512 && m <= 512);
}

int64_t detail::grad_weight_images(int64_t m, int64_t k, int64_t n) {
  if (k * n > 32768) return 1;
  for (int64_t images = 1024; images > 1; images /= 2)
    if (m % images == 0 && m / images >= 128) return images;
  return 1;
}

std::optional<bool> detail::cpu_gemm_override(const char* value) {
  if (value == nullptr || *value == '\0') return std::nullopt;
  const std::string v = value;
  if (v == "onednn") return true;
  if (v == "openblas") return false;
  throw UsageError("LIFTKIT_CPU_GEMM=" + v + ": expected openblas or onednn (or unset: oneDNN on CPUs with AVX-512)");
}

torch::Tensor detail::transposed(const torch::Tensor& w) {
  TORCH_CHECK(w.dim() == 2, "transposed: w must be [N, K], got ", w.sizes());
  if (!w.device().is_cpu() || w.scalar_type() != torch::kFloat) return w.t().contiguous();
  const torch::Tensor src = w.contiguous();
  const int64_t n = src.size(0), k = src.size(1);
  torch::Tensor out = torch::empty({k, n}, src.options());
  const float* ip = src.data_ptr<float>();
  float* op = out.data_ptr<float>();
  // Whole tiles of output rows per thread, kCopyGrain elements or more each.
  const int64_t tiles = (k + kTile - 1) / kTile;
  at::parallel_for(0, tiles, std::max<int64_t>(1, kCopyGrain / std::max<int64_t>(1, n * kTile)),
                   [&](int64_t t0, int64_t t1) { transpose_rows_f(ip, op, n, k, t0 * kTile, std::min(k, t1 * kTile)); });
  return out;
}

torch::Tensor detail::rows_matmul_onednn(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias) {
  return OnednnRowsMatmulFn::apply(x.contiguous(), w.contiguous(),
                                   bias.defined() ? bias : torch::empty({0}, x.options()));
}

torch::Tensor rows_matmul(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias) {
  TORCH_CHECK(x.dim() == 2 && w.dim() == 2 && w.size(1) == x.size(1), "rows_matmul: x [M, K] and w [N, K] expected, got ",
              x.sizes(), " and ", w.sizes());
  if (takes_onednn(x, matmul_dtype(x), matmul_dtype(w)) && (!bias.defined() || bias.scalar_type() == torch::kFloat))
    return detail::rows_matmul_onednn(x, w, bias);
  return bias.defined() ? torch::addmm(bias, x, w.t()) : x.mm(w.t());
}

torch::Tensor strided_conv_rows(const torch::Tensor& x, const torch::Tensor& weight,
                                const torch::Tensor& bias) {
  check_conv_args("strided_conv_rows", x, weight, bias);
  const int64_t n = x.size(0), c_in = x.size(1), c_out = weight.size(0), w = weight.size(2);
  TORCH_CHECK(n % w == 0, "strided_conv_rows: rows ", n, " not a multiple of width ", w);
  // Row r of the reshaped x holds frames r*W .. r*W+W-1, tap-major: [W, C_in].
  const torch::Tensor xs = x.reshape({n / w, w * c_in});  // [N/W, W*C_in]
  // The weight tap-major: a view for W = 1, else a copy (its gradient copied back) in one node.
  const torch::Tensor wt = w == 1 ? weight.reshape({c_out, c_in}) : TapMajorWeightFn::apply(weight);
  return rows_matmul(xs, wt, bias);  // [N/W, C_out]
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
