// Fused batch norm + ReLU + dropout over rows [N, C] (see layers.h): one pass forward,
// one pass backward, batch statistics reduced deterministically.
#include "models/layers.h"
#include "models/mask_hash.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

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

// Per-row kernels over x [N, C]; the float versions are cloned for AVX-512/AVX2.
template <typename T>
__attribute__((always_inline)) inline void col_sum(const T* x, int64_t r0, int64_t r1, int64_t c,
                                                   const double* mean, double* acc) {
  for (int64_t r = r0; r < r1; ++r) {
    const T* xr = x + r * c;
    if (mean == nullptr) {
      for (int64_t j = 0; j < c; ++j) acc[j] += static_cast<double>(xr[j]);
    } else {
      for (int64_t j = 0; j < c; ++j) {
        const double d = static_cast<double>(xr[j]) - mean[j];
        acc[j] += d * d;
      }
    }
  }
}

// y = relu(x * a + b), then keep-masked and scaled when `mask`.
template <typename T>
__attribute__((always_inline)) inline void bn_forward(const T* x, T* y, int64_t r0, int64_t r1,
                                                      int64_t c, const T* a, const T* b, bool mask,
                                                      uint64_t seed, uint32_t thr, T scale) {
  for (int64_t r = r0; r < r1; ++r) {
    const T* xr = x + r * c;
    T* yr = y + r * c;
    if (!mask) {
      for (int64_t j = 0; j < c; ++j) {
        const T z = xr[j] * a[j] + b[j];
        yr[j] = z > T(0) ? z : T(0);
      }
    } else {
      const uint64_t base = static_cast<uint64_t>(r * c);
      for (int64_t j = 0; j < c; ++j) {
        const T z = xr[j] * a[j] + b[j];
        const T m = mask_hash(seed, base + static_cast<uint64_t>(j)) >= thr ? scale : T(0);
        yr[j] = (z > T(0) ? z : T(0)) * m;
      }
    }
  }
}

// Backward pieces. gz = dL/d(bn output) = y > 0 ? g * scale : 0 (y > 0 exactly where the
// element passed ReLU and mask), xhat = (x - mean) * invstd.
//   sums:  acc[j] += gz, acc[C + j] += gz * xhat       (dbeta, dgamma)
//   input: dx = k * (gz - dbeta / N - xhat * dgamma / N), k = gamma * invstd
template <typename T>
__attribute__((always_inline)) inline void bn_backward_sums(const T* x, const T* y, const T* g,
                                                            int64_t r0, int64_t r1, int64_t c,
                                                            const T* mean, const T* invstd, T scale,
                                                            double* acc) {
  for (int64_t r = r0; r < r1; ++r) {
    const T *xr = x + r * c, *yr = y + r * c, *gr = g + r * c;
    for (int64_t j = 0; j < c; ++j) {
      const T gz = gr[j] * (yr[j] > T(0) ? scale : T(0));
      acc[j] += static_cast<double>(gz);
      acc[c + j] += static_cast<double>(gz * (xr[j] - mean[j]) * invstd[j]);
    }
  }
}

template <typename T>
__attribute__((always_inline)) inline void bn_backward_input(
    const T* x, const T* y, const T* g, T* dx, int64_t r0, int64_t r1, int64_t c, const T* mean,
    const T* invstd, const T* k, const T* dbeta_n, const T* dgamma_n, T scale) {
  for (int64_t r = r0; r < r1; ++r) {
    const T *xr = x + r * c, *yr = y + r * c, *gr = g + r * c;
    T* dxr = dx + r * c;
    for (int64_t j = 0; j < c; ++j) {
      const T gz = gr[j] * (yr[j] > T(0) ? scale : T(0));
      const T xhat = (xr[j] - mean[j]) * invstd[j];
      dxr[j] = k[j] * (gz - dbeta_n[j] - xhat * dgamma_n[j]);
    }
  }
}

LIFTKIT_SIMD_CLONES void col_sum_f(const float* x, int64_t r0, int64_t r1, int64_t c,
                                   const double* mean, double* acc) {
  col_sum<float>(x, r0, r1, c, mean, acc);
}
LIFTKIT_SIMD_CLONES void bn_forward_f(const float* x, float* y, int64_t r0, int64_t r1, int64_t c,
                                      const float* a, const float* b, bool mask, uint64_t seed,
                                      uint32_t thr, float scale) {
  bn_forward<float>(x, y, r0, r1, c, a, b, mask, seed, thr, scale);
}
LIFTKIT_SIMD_CLONES void bn_backward_sums_f(const float* x, const float* y, const float* g,
                                            int64_t r0, int64_t r1, int64_t c, const float* mean,
                                            const float* invstd, float scale, double* acc) {
  bn_backward_sums<float>(x, y, g, r0, r1, c, mean, invstd, scale, acc);
}
LIFTKIT_SIMD_CLONES void bn_backward_input_f(const float* x, const float* y, const float* g,
                                             float* dx, int64_t r0, int64_t r1, int64_t c,
                                             const float* mean, const float* invstd, const float* k,
                                             const float* dbeta_n, const float* dgamma_n,
                                             float scale) {
  bn_backward_input<float>(x, y, g, dx, r0, r1, c, mean, invstd, k, dbeta_n, dgamma_n, scale);
}

// Dispatch: float goes to the cloned kernels, double (tests) to the plain templates.
template <typename T, typename... A>
void run_col_sum(const T* x, A... a) {
  if constexpr (std::is_same_v<T, float>)
    col_sum_f(x, a...);
  else
    col_sum<T>(x, a...);
}
template <typename T, typename... A>
void run_bn_forward(const T* x, A... a) {
  if constexpr (std::is_same_v<T, float>)
    bn_forward_f(x, a...);
  else
    bn_forward<T>(x, a...);
}
template <typename T, typename... A>
void run_bn_backward_sums(const T* x, A... a) {
  if constexpr (std::is_same_v<T, float>)
    bn_backward_sums_f(x, a...);
  else
    bn_backward_sums<T>(x, a...);
}
template <typename T, typename... A>
void run_bn_backward_input(const T* x, A... a) {
  if constexpr (std::is_same_v<T, float>)
    bn_backward_input_f(x, a...);
  else
    bn_backward_input<T>(x, a...);
}

// A copy (never a view: v is usually a local) of v[offset, offset + n) as `type`.
torch::Tensor to_tensor(const std::vector<double>& v, int64_t offset, int64_t n,
                        torch::ScalarType type) {
  return torch::from_blob(const_cast<double*>(v.data() + offset), {n}, torch::kDouble)
      .to(type, /*non_blocking=*/false, /*copy=*/true);
}

// Training-mode BN (batch statistics) + ReLU + dropout on rows, with the running
// statistics updated in place as BatchNorm1d::forward would.
struct BnReluDropoutFn : public torch::autograd::Function<BnReluDropoutFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x_in,
                               const torch::Tensor& weight, const torch::Tensor& bias,
                               torch::Tensor running_mean, torch::Tensor running_var,
                               double momentum, double eps, double p, int64_t seed) {
    const torch::Tensor x = x_in.contiguous();
    const int64_t n = x.size(0), c = x.size(1);
    torch::Tensor y = torch::empty_like(x), mean, invstd, var;
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "batch_norm_relu_dropout_rows", [&] {
      const scalar_t* xp = x.data_ptr<scalar_t>();
      std::vector<double> m = reduce_columns(n, c, 1, [&](int64_t r0, int64_t r1, double* acc) {
        run_col_sum<scalar_t>(xp, r0, r1, c, static_cast<const double*>(nullptr), acc);
      });
      for (auto& v : m) v /= static_cast<double>(n);
      std::vector<double> v = reduce_columns(n, c, 1, [&](int64_t r0, int64_t r1, double* acc) {
        run_col_sum<scalar_t>(xp, r0, r1, c, static_cast<const double*>(m.data()), acc);
      });
      for (auto& e : v) e /= static_cast<double>(n);  // biased, as BN normalises with
      mean = to_tensor(m, 0, c, x.scalar_type());
      var = to_tensor(v, 0, c, x.scalar_type());
      invstd = torch::rsqrt(var + eps);
      const torch::Tensor a = (weight.detach() * invstd).contiguous();
      const torch::Tensor b = (bias.detach() - mean * a).contiguous();
      const scalar_t* ap = a.data_ptr<scalar_t>();
      const scalar_t* bp = b.data_ptr<scalar_t>();
      scalar_t* yp = y.data_ptr<scalar_t>();
      const uint32_t thr = drop_threshold(p);
      const auto scale = static_cast<scalar_t>(1.0 / (1.0 - p));
      for_rows(n, [&](int64_t r0, int64_t r1) {
        run_bn_forward<scalar_t>(xp, yp, r0, r1, c, ap, bp, p > 0.0, static_cast<uint64_t>(seed),
                                 thr, scale);
      });
    });
    {
      torch::NoGradGuard no_grad;
      running_mean.mul_(1.0 - momentum).add_(mean.to(running_mean.scalar_type()), momentum);
      const double unbiased = static_cast<double>(n) / static_cast<double>(n - 1);
      running_var.mul_(1.0 - momentum).add_(var.to(running_var.scalar_type()), momentum * unbiased);
    }
    ctx->saved_data["p"] = p;
    ctx->save_for_backward({x, y, weight, mean, invstd});
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &y = saved[1], &weight = saved[2];
    const torch::Tensor &mean = saved[3], &invstd = saved[4];
    const torch::Tensor g = grads[0].contiguous();
    const int64_t n = x.size(0), c = x.size(1);
    const double p = ctx->saved_data["p"].toDouble();
    torch::Tensor dx = torch::empty_like(x), dgamma, dbeta;
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "batch_norm_relu_dropout_rows_backward", [&] {
      const scalar_t *xp = x.data_ptr<scalar_t>(), *yp = y.data_ptr<scalar_t>();
      const scalar_t* gp = g.data_ptr<scalar_t>();
      const scalar_t *mp = mean.data_ptr<scalar_t>(), *ip = invstd.data_ptr<scalar_t>();
      const auto scale = static_cast<scalar_t>(1.0 / (1.0 - p));
      const std::vector<double> sums =
          reduce_columns(n, c, 2, [&](int64_t r0, int64_t r1, double* acc) {
            run_bn_backward_sums<scalar_t>(xp, yp, gp, r0, r1, c, mp, ip, scale, acc);
          });
      dbeta = to_tensor(sums, 0, c, x.scalar_type());
      dgamma = to_tensor(sums, c, c, x.scalar_type());
      const torch::Tensor k = (weight.detach() * invstd).contiguous();
      const torch::Tensor dbeta_n = dbeta / static_cast<double>(n);
      const torch::Tensor dgamma_n = dgamma / static_cast<double>(n);
      const scalar_t* kp = k.data_ptr<scalar_t>();
      const scalar_t *dbp = dbeta_n.data_ptr<scalar_t>(), *dgp = dgamma_n.data_ptr<scalar_t>();
      scalar_t* dxp = dx.data_ptr<scalar_t>();
      for_rows(n, [&](int64_t r0, int64_t r1) {
        run_bn_backward_input<scalar_t>(xp, yp, gp, dxp, r0, r1, c, mp, ip, kp, dbp, dgp, scale);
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
            torch::Tensor()};
  }
};

}  // namespace

torch::Tensor batch_norm_relu_dropout_rows(const torch::Tensor& x, torch::nn::BatchNorm1d& bn,
                                           double p, bool training) {
  check_p(p);
  TORCH_CHECK(x.dim() == 2 && x.size(1) == bn->options.num_features(),
              "batch_norm_relu_dropout_rows: x must be [N, ", bn->options.num_features(), "], got ",
              x.sizes());
  const bool fused = bn->is_training() && fast_path(x) && bn->options.affine() &&
                     bn->options.track_running_stats() &&
                     x.scalar_type() == bn->weight.scalar_type();
  if (!fused) return relu_dropout(bn(x), p, training);
  TORCH_CHECK(x.size(0) > 1,
              "batch_norm_relu_dropout_rows: training-mode batch norm needs "
              "more than one row");
  // BatchNorm1d::forward's bookkeeping: count the batch; no momentum means a running
  // average over all batches so far.
  double factor = 0.0;
  {
    torch::NoGradGuard no_grad;
    bn->num_batches_tracked += 1;
    factor = bn->options.momentum().has_value() ? *bn->options.momentum()
                                                : 1.0 / bn->num_batches_tracked.item<double>();
  }
  const double p_used = training ? p : 0.0;
  const uint64_t seed = p_used > 0.0 ? next_dropout_seed() : 0;
  return BnReluDropoutFn::apply(x, bn->weight, bn->bias, bn->running_mean, bn->running_var, factor,
                                bn->options.eps(), p_used, seed_bits(seed));
}

}  // namespace liftkit::models
