// Fused batch norm + ReLU + dropout over rows [N, C] (see layers.h): forward a statistics
// pass and an output pass over x, backward a sums pass and an input-gradient pass; batch
// statistics reduced deterministically.
#include "models/layers.h"
#include "models/mask_hash.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include "core/error.h"

namespace liftkit::models {

using namespace detail;

namespace {

// Rows are split into a few chunks per thread; each chunk reduces into its own [C]
// partial sums (in double: 9216 rows of float would otherwise lose ~4 digits), which
// are then added up in chunk order, so results do not depend on thread timing.
struct RowChunks {
  explicit RowChunks(int64_t rows)
      : n(rows),
        count(std::max<int64_t>(1, std::min<int64_t>(rows / 32, 4 * at::get_num_threads()))) {}
  int64_t begin(int64_t k) const { return n * k / count; }
  int64_t end(int64_t k) const { return n * (k + 1) / count; }
  int64_t n, count;
};

// body(r0, r1, acc) accumulates `width` blocks of C sums over rows r0..r1-1.
template <typename Body>
std::vector<double> reduce_columns(int64_t n, int64_t c, int64_t width, const Body& body) {
  const RowChunks chunks(n);
  std::vector<double> part(static_cast<size_t>(chunks.count * width * c), 0.0);
  at::parallel_for(0, chunks.count, 1, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) body(chunks.begin(k), chunks.end(k), &part[k * width * c]);
  });
  std::vector<double> out(static_cast<size_t>(width * c), 0.0);
  for (int64_t k = 0; k < chunks.count; ++k) {
    for (int64_t i = 0; i < width * c; ++i) out[i] += part[k * width * c + i];
  }
  return out;
}

template <typename Body>
void for_rows(int64_t n, const Body& body) {
  const RowChunks chunks(n);
  at::parallel_for(0, chunks.count, 1, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) body(chunks.begin(k), chunks.end(k));
  });
}

// Where the fused BN writes relu(bn(x)) and reads its gradient: x's own layout, or tap
// order (batch_norm_relu_rows_taps): x's memory viewed [G, w, P, L] with the middle axes
// swapped, so that chunk ch = (g w + k) P + p of L elements moves whole to (g P + p) w + k.
struct TapOrder {
  int64_t w = 1, parts = 1, chunk = 1;
  bool active() const { return w > 1 && parts > 1; }
  int64_t to(int64_t ch) const {
    const int64_t group = ch / (w * parts), rem = ch % (w * parts);
    return (group * parts + rem % parts) * w + rem / parts;
  }
};

// Row r of y (and of g in backward) for x [N, C]: at y + offset(r), in chunks of `chunk`
// features spaced `stride` apart (feature j at (j / chunk) * stride + j % chunk). x's
// layout: one chunk of C at r C; tap order: chunks of L at L w.
struct RowsOut {
  int64_t c = 1, chunk = 1, stride = 1;
  TapOrder taps;
  RowsOut(int64_t c_, const TapOrder& t)
      : c(c_), chunk(t.active() ? t.chunk : c_), stride(t.active() ? t.w * t.chunk : c_), taps(t) {}
  __attribute__((always_inline)) int64_t offset(int64_t r) const {
    return taps.active() ? taps.to(r * (c / chunk)) * chunk : r * c;
  }
};

// Per-row kernels over x [N, C] of storage type S (float, double or bf16 bits), computed in
// T = Compute<S>; the float and bf16 versions are cloned for AVX-512/AVX2. The statistics
// and the backward take rows kRowBlock at a time where that measured faster: every
// feature's [C] vectors and double sums loaded once for the block, and its rows added in
// row order, so the sums are the same, bit for bit, as row by row. Row by row, a per-joint
// BN's 17 x 512 features re-read those vectors (up to seven floats and two doubles a
// feature) from L2 for each element, and that, not memory, bounded its passes
// (docs/scaling.md item 23).
constexpr int kRowBlock = 4;

// Whether the kernel with the blocks' threshold `from` takes c features kRowBlock rows at a
// time: measured on GCNAttention's and VideoPose3D's shapes, blocks won at 64 features and
// from 2,048 (statistics) or 512 (backward) features up, and lost in between (the
// statistics at 512-1,088 features, the backward at 128 and 256; 128 and 256 were not
// timed for the statistics alone).
inline bool row_blocks_pay(int64_t c, int64_t from) { return c <= 64 || c >= from; }
constexpr int64_t kStatsBlocksFrom = 2048, kBackwardBlocksFrom = 512;

// body(R, r) for rows r..r+R-1 of r0..r1 (R an integral_constant): blocks of kRowBlock when
// `blocks`, then single rows.
template <typename Body>
__attribute__((always_inline)) inline void for_row_blocks(int64_t r0, int64_t r1, bool blocks, const Body& body) {
  int64_t r = r0;
  if (blocks)
    for (; r + kRowBlock <= r1; r += kRowBlock) body(std::integral_constant<int, kRowBlock>{}, r);
  for (; r < r1; ++r) body(std::integral_constant<int, 1>{}, r);
}

template <typename S>
__attribute__((always_inline)) inline void col_sum(const S* x, int64_t r0, int64_t r1, int64_t c, double* acc) {
  // acc[j] += x_rj, acc[C + j] += x_rj^2: the mean and the variance E[x^2] - mean^2 from one
  // read of x. In double, each square of a float is exact and the cancellation costs
  // ~1e-16 (mean / std)^2 of the variance: nothing a float BN could see.
  for_row_blocks(r0, r1, row_blocks_pay(c, kStatsBlocksFrom), [&](auto rows, int64_t r) __attribute__((always_inline)) {
    constexpr int R = decltype(rows)::value;
    const S* xr = x + r * c;
    LIFTKIT_IVDEP
    for (int64_t j = 0; j < c; ++j) {
      double s = acc[j], q = acc[c + j];
#pragma GCC unroll 8
      for (int i = 0; i < R; ++i) {
        const double d = static_cast<double>(load(xr[i * c + j]));
        s += d;
        q += d * d;
      }
      acc[j] = s;
      acc[c + j] = q;
    }
  });
}

// y = relu(x * a + b), then keep-masked and scaled when `mask` (x's layout only). Row by
// row: with only a and b to re-read, blocks of rows did not pay.
template <typename S, typename T = Compute<S>>
__attribute__((always_inline)) inline void bn_forward(const S* x, S* y, int64_t r0, int64_t r1, int64_t c,
                                                      const T* a, const T* b, bool mask, uint64_t seed,
                                                      uint32_t thr, T scale, const RowsOut& out) {
  for (int64_t r = r0; r < r1; ++r) {
    const S* xr = x + r * c;
    if (!mask) {
      S* yr = y + out.offset(r);
      for (int64_t j0 = 0, q = 0; j0 < c; j0 += out.chunk, ++q) {
        S* yq = yr + q * out.stride - j0;
        for (int64_t j = j0; j < j0 + out.chunk; ++j) {
          const T z = load(xr[j]) * a[j] + b[j];
          yq[j] = store<S>(relu_of(z));
        }
      }
    } else {
      S* yr = y + r * c;
      const uint64_t base = static_cast<uint64_t>(r * c);
      for (int64_t j = 0; j < c; ++j) {
        const T z = load(xr[j]) * a[j] + b[j];
        yr[j] = store<S>(relu_of(z) * keep_factor(seed, base + static_cast<uint64_t>(j), thr, scale));
      }
    }
  }
}

// Backward pieces. gz = dL/d(bn output) = y > 0 ? g * scale : 0 (y > 0 exactly where the
// element passed ReLU and mask), xhat = (x - mean) * invstd. Without dropout, za/zb (the
// forward's a, b) give the ReLU's test x * a + b > 0 from x itself, bit for bit the
// forward's, and y is not read (nor kept): one array fewer per pass. Null: read y.
//   sums:  acc[j] += gz, acc[c + j] += gz * xhat      (dbeta, dgamma)
//   input: dx = k * (gz - dbeta / N - xhat * dgamma / N), k = gamma * invstd
// Every chunk j0..j1-1 of rows r..r+R-1 for the backward: body(j0, j1, gz), gz(i, j, xv) as
// above for feature j of row r + i, whose value in x is xv (g and y read through `out`).
template <int R, typename S, typename T, typename Body>
__attribute__((always_inline)) inline void for_gz_chunks(const S* y, const S* g, int64_t r, T scale, const T* za,
                                                         const T* zb, const RowsOut& out, const Body& body) {
  int64_t row_off[R];  // once a row: tap order's offset takes two divisions
  for (int i = 0; i < R; ++i) row_off[i] = out.offset(r + i);
  for (int64_t j0 = 0, q = 0; j0 < out.c; j0 += out.chunk, ++q) {
    int64_t off[R];
    for (int i = 0; i < R; ++i) off[i] = row_off[i] + q * out.stride - j0;
    if (za) {
      body(j0, j0 + out.chunk, [&](int i, int64_t j, T xv) __attribute__((always_inline)) {
        return load(g[off[i] + j]) * (xv * za[j] + zb[j] > T(0) ? scale : T(0));
      });
    } else {
      body(j0, j0 + out.chunk, [&](int i, int64_t j, T) __attribute__((always_inline)) {
        return load(g[off[i] + j]) * (load(y[off[i] + j]) > T(0) ? scale : T(0));
      });
    }
  }
}

template <typename S, typename T = Compute<S>>
__attribute__((always_inline)) inline void bn_backward_sums(const S* x, const S* y, const S* g, int64_t r0,
                                                            int64_t r1, int64_t c, const T* mean, const T* invstd,
                                                            T scale, const T* za, const T* zb, double* acc,
                                                            const RowsOut& out) {
  for_row_blocks(r0, r1, row_blocks_pay(c, kBackwardBlocksFrom), [&](auto rows, int64_t r) __attribute__((always_inline)) {
    constexpr int R = decltype(rows)::value;
    const S* xr = x + r * c;
    for_gz_chunks<R>(y, g, r, scale, za, zb, out,
                     [&](int64_t j0, int64_t j1, const auto& gz) __attribute__((always_inline)) {
                       LIFTKIT_IVDEP
                       for (int64_t j = j0; j < j1; ++j) {
                         double s = acc[j], q = acc[c + j];
                         const T mj = mean[j], ij = invstd[j];
#pragma GCC unroll 8
                         for (int i = 0; i < R; ++i) {
                           const T xv = load(xr[i * c + j]);
                           const T gzv = gz(i, j, xv);
                           s += static_cast<double>(gzv);
                           q += static_cast<double>(gzv * (xv - mj) * ij);
                         }
                         acc[j] = s;
                         acc[c + j] = q;
                       }
                     });
  });
}

template <typename S, typename T = Compute<S>>
__attribute__((always_inline)) inline void bn_backward_input(const S* x, const S* y, const S* g, S* dx, int64_t r0,
                                                             int64_t r1, int64_t c, const T* mean, const T* invstd,
                                                             const T* k, const T* dbeta_n, const T* dgamma_n, T scale,
                                                             const T* za, const T* zb, const RowsOut& out) {
  for_row_blocks(r0, r1, row_blocks_pay(c, kBackwardBlocksFrom), [&](auto rows, int64_t r) __attribute__((always_inline)) {
    constexpr int R = decltype(rows)::value;
    const S* xr = x + r * c;
    S* dxr = dx + r * c;
    for_gz_chunks<R>(y, g, r, scale, za, zb, out,
                     [&](int64_t j0, int64_t j1, const auto& gz) __attribute__((always_inline)) {
                       LIFTKIT_IVDEP
                       for (int64_t j = j0; j < j1; ++j) {
                         const T mj = mean[j], ij = invstd[j], kj = k[j], dbj = dbeta_n[j], dgj = dgamma_n[j];
#pragma GCC unroll 8
                         for (int i = 0; i < R; ++i) {
                           const T xv = load(xr[i * c + j]);
                           const T xhat = (xv - mj) * ij;
                           dxr[i * c + j] = store<S>(kj * (gz(i, j, xv) - dbj - xhat * dgj));
                         }
                       }
                     });
  });
}

// The cloned instances: float (`_f`) and bf16 bits (`_bf`), whose parameters are float.
#define LIFTKIT_BN_KERNELS(SUFFIX, S)                                                                      \
  LIFTKIT_SIMD_CLONES void col_sum##SUFFIX(const S* x, int64_t r0, int64_t r1, int64_t c, double* acc) {  \
    col_sum<S>(x, r0, r1, c, acc);                                                                         \
  }                                                                                                        \
  LIFTKIT_SIMD_CLONES void bn_forward##SUFFIX(const S* x, S* y, int64_t r0, int64_t r1, int64_t c,         \
                                              const float* a, const float* b, bool mask, uint64_t seed,    \
                                              uint32_t thr, float scale, const RowsOut& out) {             \
    bn_forward<S>(x, y, r0, r1, c, a, b, mask, seed, thr, scale, out);                                     \
  }                                                                                                        \
  LIFTKIT_SIMD_CLONES void bn_backward_sums##SUFFIX(const S* x, const S* y, const S* g, int64_t r0,        \
                                                    int64_t r1, int64_t c, const float* mean,              \
                                                    const float* invstd, float scale, const float* za,     \
                                                    const float* zb, double* acc, const RowsOut& out) {    \
    bn_backward_sums<S>(x, y, g, r0, r1, c, mean, invstd, scale, za, zb, acc, out);                        \
  }                                                                                                        \
  LIFTKIT_SIMD_CLONES void bn_backward_input##SUFFIX(                                                      \
      const S* x, const S* y, const S* g, S* dx, int64_t r0, int64_t r1, int64_t c, const float* mean,     \
      const float* invstd, const float* k, const float* dbeta_n, const float* dgamma_n, float scale,        \
      const float* za, const float* zb, const RowsOut& out) {                                              \
    bn_backward_input<S>(x, y, g, dx, r0, r1, c, mean, invstd, k, dbeta_n, dgamma_n, scale, za, zb, out);  \
  }
LIFTKIT_BN_KERNELS(_f, float)
LIFTKIT_BN_KERNELS(_bf, Bf16Bits)
#undef LIFTKIT_BN_KERNELS

LIFTKIT_CLONE_DISPATCH(col_sum)
LIFTKIT_CLONE_DISPATCH(bn_forward)
LIFTKIT_CLONE_DISPATCH(bn_backward_sums)
LIFTKIT_CLONE_DISPATCH(bn_backward_input)

// Sums `v` across ranks in place through the installed all-reduce.
void all_reduce_sum_doubles(const AllReduceSum& sync, std::vector<double>& v) {
  torch::Tensor t = torch::from_blob(v.data(), {static_cast<int64_t>(v.size())}, torch::kDouble);
  sync(t);
}

// A copy (never a view: v is usually a local) of v[offset, offset + n) as `type`.
torch::Tensor to_tensor(const std::vector<double>& v, int64_t offset, int64_t n,
                        torch::ScalarType type) {
  return torch::from_blob(const_cast<double*>(v.data() + offset), {n}, torch::kDouble)
      .to(type, /*non_blocking=*/false, /*copy=*/true);
}

// running = (1 - momentum) running + momentum batch, from the batch's mean and biased
// variance in double (the variance made unbiased over `rows`), for float or double buffers
// on the CPU (the fused path's); computed in double, rounded once.
void update_running_stats(torch::Tensor& running_mean, torch::Tensor& running_var, const std::vector<double>& mean,
                          const std::vector<double>& var, int64_t rows, double momentum) {
  const double unbiased = static_cast<double>(rows) / static_cast<double>(rows - 1);
  const auto c = static_cast<int64_t>(mean.size());
  auto update = [&](torch::Tensor& r, const std::vector<double>& batch, double factor) {
    TORCH_CHECK(r.device().is_cpu() && r.is_contiguous() && r.numel() == c,
                "batch_norm_relu_dropout_rows: running statistics must be contiguous [", c, "] on the CPU");
    AT_DISPATCH_FLOATING_TYPES(r.scalar_type(), "update_running_stats", [&] {
      scalar_t* rp = r.data_ptr<scalar_t>();
      for (int64_t j = 0; j < c; ++j)
        rp[j] = static_cast<scalar_t>((1.0 - momentum) * static_cast<double>(rp[j]) + momentum * factor * batch[j]);
    });
  };
  torch::NoGradGuard no_grad;
  update(running_mean, mean, 1.0);
  update(running_var, var, unbiased);
}

// A training batch's statistics of x's rows [N, C] (every rank's rows with `sync`): the mean
// and biased variance in double (m, v), then as T the mean and invstd that the backward
// keeps and the affine a, b of bn(x) = a x + b.
template <typename T>
struct BatchMoments {
  std::vector<double> m, v;
  torch::Tensor mean, invstd;
  std::vector<T> a, b;
  int64_t rows = 0;  // the rows they cover: N, or every rank's with sync
};

template <typename S, typename T = Compute<S>>
BatchMoments<T> batch_moments(const S* xp, int64_t n, int64_t c, const AllReduceSum* sync, const torch::Tensor& weight,
                              const torch::Tensor& bias, double eps) {
  BatchMoments<T> out;
  out.rows = n;
  std::vector<double> sums =
      reduce_columns(n, c, 2, [&](int64_t r0, int64_t r1, double* acc) { run_col_sum<S>(xp, r0, r1, c, acc); });
  // train.sync_bn: the sums of every rank's rows together, in one all-reduce.
  if (sync) {
    sums.push_back(static_cast<double>(n));
    all_reduce_sum_doubles(*sync, sums);
    out.rows = static_cast<int64_t>(std::llround(sums.back()));
    sums.pop_back();
  }
  out.m.resize(static_cast<size_t>(c));
  out.v.resize(static_cast<size_t>(c));
  for (int64_t j = 0; j < c; ++j) {
    out.m[j] = sums[j] / static_cast<double>(out.rows);
    // biased, as BN normalises with
    out.v[j] = std::max(0.0, sums[c + j] / static_cast<double>(out.rows) - out.m[j] * out.m[j]);
  }
  // The [C] vectors in plain loops (about 15 small tensor ops per layer otherwise).
  const auto vec_options = torch::TensorOptions().dtype(weight.scalar_type()).device(weight.device());
  out.mean = torch::empty({c}, vec_options);
  out.invstd = torch::empty({c}, vec_options);
  const torch::Tensor w = weight.contiguous(), bias_c = bias.contiguous();
  const T *wp = w.data_ptr<T>(), *bias_p = bias_c.data_ptr<T>();
  T *mean_p = out.mean.template data_ptr<T>(), *inv_p = out.invstd.template data_ptr<T>();
  out.a.resize(static_cast<size_t>(c));
  out.b.resize(static_cast<size_t>(c));
  for (int64_t j = 0; j < c; ++j) {
    mean_p[j] = static_cast<T>(out.m[j]);
    inv_p[j] = T(1) / std::sqrt(static_cast<T>(out.v[j]) + static_cast<T>(eps));
    out.a[j] = wp[j] * inv_p[j];
    out.b[j] = bias_p[j] - mean_p[j] * out.a[j];
  }
  return out;
}

// Training-mode BN (batch statistics) + ReLU + dropout on rows, with the running
// statistics updated in place as BatchNorm1d::forward would.
struct BnReluDropoutFn : public torch::autograd::Function<BnReluDropoutFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x_in,
                               const torch::Tensor& weight, const torch::Tensor& bias,
                               torch::Tensor running_mean, torch::Tensor running_var,
                               double momentum, double eps, double p, int64_t seed, int64_t tap_w,
                               int64_t tap_parts, int64_t tap_chunk) {
    RECORD_FUNCTION("liftkit::bn_relu_dropout", std::vector<c10::IValue>());  // named in bench train --profile
    const torch::Tensor x = x_in.contiguous();
    const int64_t n = x.size(0), c = x.size(1);
    const TapOrder taps{tap_w, tap_parts, tap_chunk};
    LIFTKIT_ASSERT(!taps.active() || p == 0.0, "tap order is for BN + ReLU without dropout");
    const AllReduceSum* sync = batch_norm_sync();
    int64_t rows = n;  // rows the statistics cover: n, or every rank's with sync
    // bf16 x: y is bf16 too; the statistics and every [C] vector are float.
    const torch::ScalarType ctype = compute_type(x.scalar_type());
    torch::Tensor y = torch::empty_like(x), mean, invstd;
    // Without dropout (float / double y) the backward tests the ReLU on x * a + b and needs
    // a and b, not y. bf16 y is not used that way: a positive z below bf16's range rounds to 0.
    const bool relu_from_x = p == 0.0 && x.scalar_type() != torch::kBFloat16;
    torch::Tensor za, zb;
    dispatch_storage(x.scalar_type(), "batch_norm_relu_dropout_rows", [&](auto tag) {
      using S = decltype(tag);
      using T = Compute<S>;
      const S* xp = data_as<S>(x);
      BatchMoments<T> bm = batch_moments<S>(xp, n, c, sync, weight, bias, eps);
      rows = bm.rows;
      const auto vec_options = torch::TensorOptions().dtype(ctype).device(x.device());
      mean = bm.mean;
      invstd = bm.invstd;
      std::vector<T>& a = bm.a;
      std::vector<T>& b = bm.b;
      S* yp = data_as<S>(y);
      const uint32_t thr = drop_threshold(p);
      const auto scale = static_cast<T>(1.0 / (1.0 - p));
      const RowsOut out(c, taps);
      for_rows(n, [&](int64_t r0, int64_t r1) {
        run_bn_forward<S>(xp, yp, r0, r1, c, a.data(), b.data(), p > 0.0, static_cast<uint64_t>(seed), thr, scale,
                          out);
      });
      if (relu_from_x) {  // a and b for the backward's ReLU test (copies: a, b are locals)
        za = torch::from_blob(a.data(), {c}, vec_options).clone();
        zb = torch::from_blob(b.data(), {c}, vec_options).clone();
      }
      // BatchNorm1d's running statistics (the unbiased variance), in double.
      update_running_stats(running_mean, running_var, bm.m, bm.v, rows, momentum);
    });
    ctx->saved_data["p"] = p;
    ctx->saved_data["rows"] = rows;
    ctx->saved_data["sync"] = sync != nullptr;
    ctx->saved_data["taps"] = std::vector<int64_t>{tap_w, tap_parts, tap_chunk};
    // Undefined tensors hold nothing: y without dropout, a and b with it.
    ctx->save_for_backward({x, relu_from_x ? torch::Tensor() : y, weight, mean, invstd, za, zb});
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    RECORD_FUNCTION("liftkit::bn_relu_dropout_backward", std::vector<c10::IValue>());
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &y = saved[1], &weight = saved[2];
    const torch::Tensor &mean = saved[3], &invstd = saved[4], &za = saved[5], &zb = saved[6];
    const bool relu_from_x = za.defined();  // else y is saved
    const int64_t n = x.size(0), c = x.size(1);
    const double p = ctx->saved_data["p"].toDouble();
    const int64_t rows = ctx->saved_data["rows"].toInt();
    const std::vector<int64_t> tap_args = ctx->saved_data["taps"].toIntVector();
    const TapOrder taps{tap_args[0], tap_args[1], tap_args[2]};
    // With sync_bn, dx needs the sums of every rank (the parameter gradients stay this
    // rank's: the gradient all-reduce adds them up).
    const AllReduceSum* sync = ctx->saved_data["sync"].toBool() ? batch_norm_sync() : nullptr;
    LIFTKIT_ASSERT(!ctx->saved_data["sync"].toBool() || sync != nullptr,
                   "sync_bn backward outside the data-parallel step that ran forward");
    // g arrives in x's dtype (bf16 from a bf16 matmul's backward, else float/double).
    const torch::Tensor g = grads[0].to(x.scalar_type()).contiguous();
    torch::Tensor dx = torch::empty_like(x), dgamma, dbeta;
    dispatch_storage(x.scalar_type(), "batch_norm_relu_dropout_rows_backward", [&](auto tag) {
      using S = decltype(tag);
      using T = Compute<S>;
      const S *xp = data_as<S>(x), *yp = relu_from_x ? nullptr : data_as<S>(y);
      const T *zap = relu_from_x ? za.data_ptr<T>() : nullptr, *zbp = relu_from_x ? zb.data_ptr<T>() : nullptr;
      const S* gp = data_as<S>(g);
      const T *mp = mean.data_ptr<T>(), *ip = invstd.data_ptr<T>();
      const auto scale = static_cast<T>(1.0 / (1.0 - p));
      const RowsOut out(c, taps);
      const std::vector<double> sums = reduce_columns(n, c, 2, [&](int64_t r0, int64_t r1, double* acc) {
        run_bn_backward_sums<S>(xp, yp, gp, r0, r1, c, mp, ip, scale, zap, zbp, acc, out);
      });
      dbeta = to_tensor(sums, 0, c, weight.scalar_type());
      dgamma = to_tensor(sums, c, c, weight.scalar_type());
      std::vector<double> all = sums;
      if (sync) all_reduce_sum_doubles(*sync, all);
      const torch::Tensor w = weight.contiguous();
      const T* wp = w.data_ptr<T>();
      std::vector<T> k(static_cast<size_t>(c)), dbeta_n(static_cast<size_t>(c)), dgamma_n(static_cast<size_t>(c));
      for (int64_t j = 0; j < c; ++j) {
        k[j] = wp[j] * ip[j];
        dbeta_n[j] = static_cast<T>(all[j] / static_cast<double>(rows));
        dgamma_n[j] = static_cast<T>(all[c + j] / static_cast<double>(rows));
      }
      const T* kp = k.data();
      const T *dbp = dbeta_n.data(), *dgp = dgamma_n.data();
      S* dxp = data_as<S>(dx);
      for_rows(n, [&](int64_t r0, int64_t r1) {
        run_bn_backward_input<S>(xp, yp, gp, dxp, r0, r1, c, mp, ip, kp, dbp, dgp, scale, zap, zbp, out);
      });
    });
    return {dx,
            dgamma,
            dbeta,
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor()};
  }
};

torch::Tensor run_fused_bn(const torch::Tensor& x, torch::nn::BatchNorm1d& bn, double p, const TapOrder& taps) {
  TORCH_CHECK(x.size(0) > 1,
              "batch_norm_relu_dropout_rows: training-mode batch norm needs "
              "more than one row");
  const double factor = count_batch_norm_batch(bn);
  const uint64_t seed = p > 0.0 ? next_dropout_seed() : 0;
  return BnReluDropoutFn::apply(x, bn->weight, bn->bias, bn->running_mean, bn->running_var, factor,
                                bn->options.eps(), p, seed_bits(seed), taps.w, taps.parts, taps.chunk);
}

}  // namespace

bool fused_bn_applies(const torch::Tensor& x, const torch::nn::BatchNorm1d& bn) {
  return bn->is_training() && fast_path(x) && bn->options.affine() && bn->options.track_running_stats() &&
         compute_type(x.scalar_type()) == bn->weight.scalar_type();
}

BatchNormBatch batch_norm_batch(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                torch::Tensor running_mean, torch::Tensor running_var, double momentum, double eps) {
  TORCH_CHECK(x.dim() == 2 && x.is_contiguous() && x.device().is_cpu() && x.size(0) > 1 &&
                  (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kDouble) &&
                  weight.scalar_type() == x.scalar_type() && weight.numel() == x.size(1),
              "batch_norm_batch: expected contiguous CPU float or double rows [N > 1, ", weight.numel(), "] of ",
              weight.scalar_type(), ", got ", x.sizes(), " of ", x.scalar_type());
  LIFTKIT_ASSERT(batch_norm_sync() == nullptr, "batch_norm_batch has no sync_bn");
  BatchNormBatch out;
  const int64_t n = x.size(0), c = x.size(1);
  dispatch_storage(x.scalar_type(), "batch_norm_batch", [&](auto tag) {
    using S = decltype(tag);
    if constexpr (!std::is_same_v<S, Bf16Bits>) {
      BatchMoments<S> bm = batch_moments<S>(data_as<S>(x), n, c, nullptr, weight, bias, eps);
      out.mean = bm.mean;
      out.invstd = bm.invstd;
      out.a = torch::from_blob(bm.a.data(), {c}, weight.options()).clone();
      out.b = torch::from_blob(bm.b.data(), {c}, weight.options()).clone();
      out.rows = bm.rows;
      update_running_stats(running_mean, running_var, bm.m, bm.v, bm.rows, momentum);
    }
  });
  return out;
}

int kernel_threads() {
  // One iteration per thread, each recording which thread ran it (the kernels' chunks go
  // to threads the same way).
  const int64_t n = at::get_num_threads();
  std::vector<int> ran(static_cast<size_t>(n), -1);
  at::parallel_for(0, n, 1, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) ran[static_cast<size_t>(i)] = at::get_thread_num();
  });
  std::sort(ran.begin(), ran.end());
  return static_cast<int>(std::unique(ran.begin(), ran.end()) - ran.begin());
}

torch::Tensor batch_norm_relu_dropout_rows(const torch::Tensor& x, torch::nn::BatchNorm1d& bn,
                                           double p, bool training) {
  check_p(p);
  TORCH_CHECK(x.dim() == 2 && x.size(1) == bn->options.num_features(),
              "batch_norm_relu_dropout_rows: x must be [N, ", bn->options.num_features(), "], got ",
              x.sizes());
  if (!fused_bn_applies(x, bn)) return relu_dropout(batch_norm_rows(x, bn), p, training);
  return run_fused_bn(x, bn, training ? p : 0.0, TapOrder{});
}

torch::Tensor batch_norm_relu_rows_taps(const torch::Tensor& x, torch::nn::BatchNorm1d& bn, int64_t w,
                                        int64_t parts, int64_t chunk) {
  TORCH_CHECK(x.dim() == 2 && x.size(1) == bn->options.num_features(),
              "batch_norm_relu_rows_taps: x must be [N, ", bn->options.num_features(), "], got ", x.sizes());
  TORCH_CHECK(w >= 1 && parts >= 1 && chunk >= 1 && x.size(1) % chunk == 0 &&
                  (x.size(0) * (x.size(1) / chunk)) % (w * parts) == 0,
              "batch_norm_relu_rows_taps: x ", x.sizes(), " is not groups of [", w, ", ", parts, ", ", chunk, "]");
  if (!fused_bn_applies(x, bn))
    return torch::relu(batch_norm_rows(x, bn)).view({-1, w, parts, chunk}).permute({0, 2, 1, 3}).reshape({-1, chunk});
  return run_fused_bn(x, bn, 0.0, TapOrder{w, parts, chunk}).view({-1, chunk});
}

}  // namespace liftkit::models
