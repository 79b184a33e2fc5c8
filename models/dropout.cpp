// Counter-based dropout: the keep mask is a hash of (seed, element index), so backward
// regenerates it instead of storing it (see layers.h).
#include "models/layers.h"
#include "models/mask_hash.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <type_traits>
#include <vector>

namespace liftkit::models {
namespace {

using namespace detail;

// y[i] = keep(i) ? x[i] * scale : 0, optionally after relu; S the storage type (float,
// double or bf16 bits), computed in T.
template <typename S, bool kRelu, typename T = Compute<S>>
__attribute__((always_inline)) inline void masked_scale(const S* x, S* y, int64_t begin,
                                                        int64_t end, uint64_t seed,
                                                        uint32_t threshold, T scale) {
  for (int64_t i = begin; i < end; ++i) {
    const T m = keep_factor(seed, static_cast<uint64_t>(i), threshold, scale);
    const T xi = load(x[i]);
    const T v = kRelu ? relu_of(xi) : xi;
    y[i] = store<S>(v * m);
  }
}

template <typename S>
__attribute__((always_inline)) inline void masked_scale_any(const S* x, S* y, int64_t b, int64_t e, uint64_t seed, uint32_t thr,
                      Compute<S> scale, bool relu) {
  if (relu) {
    masked_scale<S, true>(x, y, b, e, seed, thr, scale);
  } else {
    masked_scale<S, false>(x, y, b, e, seed, thr, scale);
  }
}
LIFTKIT_SIMD_CLONES void masked_scale_f(const float* x, float* y, int64_t b, int64_t e,
                                        uint64_t seed, uint32_t thr, float scale, bool relu) {
  masked_scale_any<float>(x, y, b, e, seed, thr, scale, relu);
}
LIFTKIT_SIMD_CLONES void masked_scale_bf(const Bf16Bits* x, Bf16Bits* y, int64_t b, int64_t e,
                                         uint64_t seed, uint32_t thr, float scale, bool relu) {
  masked_scale_any<Bf16Bits>(x, y, b, e, seed, thr, scale, relu);
}
LIFTKIT_SIMD_CLONES void masked_scale_d(const double* x, double* y, int64_t b, int64_t e,
                                        uint64_t seed, uint32_t thr, double scale, bool relu) {
  masked_scale_any<double>(x, y, b, e, seed, thr, scale, relu);
}
void run_masked_scale(const float* x, float* y, int64_t b, int64_t e, uint64_t seed, uint32_t thr,
                      double scale, bool relu) {
  masked_scale_f(x, y, b, e, seed, thr, static_cast<float>(scale), relu);
}
void run_masked_scale(const Bf16Bits* x, Bf16Bits* y, int64_t b, int64_t e, uint64_t seed,
                      uint32_t thr, double scale, bool relu) {
  masked_scale_bf(x, y, b, e, seed, thr, static_cast<float>(scale), relu);
}
void run_masked_scale(const double* x, double* y, int64_t b, int64_t e, uint64_t seed, uint32_t thr,
                      double scale, bool relu) {
  masked_scale_d(x, y, b, e, seed, thr, scale, relu);
}

LIFTKIT_SIMD_CLONES void keep_mask_u8(uint8_t* m, int64_t b, int64_t e, uint64_t seed,
                                      uint32_t thr) {
  for (int64_t i = b; i < e; ++i) m[i] = mask_hash(seed, static_cast<uint64_t>(i)) >= thr;
}

// Backward of relu+dropout from its output alone: y > 0 exactly where the element
// passed both the relu and the mask.
template <typename S, typename T = Compute<S>>
__attribute__((always_inline)) inline void relu_dropout_grad(const S* y, const S* g, S* gx,
                                                             int64_t b, int64_t e, T scale) {
  for (int64_t i = b; i < e; ++i) gx[i] = store<S>(load(g[i]) * (load(y[i]) > T(0) ? scale : T(0)));
}
LIFTKIT_SIMD_CLONES void relu_dropout_grad_bf(const Bf16Bits* y, const Bf16Bits* g, Bf16Bits* gx,
                                              int64_t b, int64_t e, float scale) {
  relu_dropout_grad<Bf16Bits>(y, g, gx, b, e, scale);
}
template <typename S>
void run_relu_dropout_grad(const S* y, const S* g, S* gx, int64_t b, int64_t e, double scale) {
  if constexpr (std::is_same_v<S, Bf16Bits>)
    relu_dropout_grad_bf(y, g, gx, b, e, static_cast<float>(scale));
  else
    relu_dropout_grad<S>(y, g, gx, b, e, static_cast<S>(scale));
}

// out = keep-masked, scaled (and optionally relu'd) copy of x; x: any shape, CPU, float,
// double or bf16 (out in x's dtype).
torch::Tensor apply_mask(const torch::Tensor& x_in, double p, uint64_t seed, bool relu) {
  const torch::Tensor x = x_in.contiguous();
  torch::Tensor y = torch::empty_like(x);
  const uint32_t thr = drop_threshold(p);
  const double scale = 1.0 / (1.0 - p);
  dispatch_storage(x.scalar_type(), "hash dropout", [&](auto tag) {
    using S = decltype(tag);
    const S* xp = data_as<S>(x);
    S* yp = data_as<S>(y);
    at::parallel_for(0, x.numel(), kGrain, [&](int64_t b, int64_t e) {
      run_masked_scale(xp, yp, b, e, seed, thr, scale, relu);
    });
  });
  return y;
}

uint64_t seed_of(const c10::IValue& v) { return static_cast<uint64_t>(v.toInt()); }

struct DropoutFn : public torch::autograd::Function<DropoutFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, double p,
                               int64_t seed) {
    ctx->saved_data["p"] = p;
    ctx->saved_data["seed"] = seed;
    ctx->saved_data["type"] = x.scalar_type();
    return apply_mask(x, p, static_cast<uint64_t>(seed), /*relu=*/false);
  }
  // The mask is regenerated from the seed: nothing of the size of x is stored.
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const double p = ctx->saved_data["p"].toDouble();
    const torch::ScalarType type = ctx->saved_data["type"].toScalarType();
    return {apply_mask(grads[0].to(type), p, seed_of(ctx->saved_data["seed"]), false), torch::Tensor(),
            torch::Tensor()};
  }
};

struct ReluDropoutFn : public torch::autograd::Function<ReluDropoutFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, double p,
                               int64_t seed) {
    torch::Tensor y = apply_mask(x, p, static_cast<uint64_t>(seed), /*relu=*/true);
    ctx->saved_data["p"] = p;
    ctx->save_for_backward({y});
    return y;
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const torch::Tensor y = ctx->get_saved_variables()[0];
    const torch::Tensor g = grads[0].to(y.scalar_type()).contiguous();
    const double scale = 1.0 / (1.0 - ctx->saved_data["p"].toDouble());
    torch::Tensor gx = torch::empty_like(y);
    dispatch_storage(y.scalar_type(), "relu_dropout_backward", [&](auto tag) {
      using S = decltype(tag);
      const S* yp = data_as<S>(y);
      const S* gp = data_as<S>(g);
      S* gxp = data_as<S>(gx);
      at::parallel_for(0, y.numel(), kGrain, [&](int64_t b, int64_t e) {
        run_relu_dropout_grad<S>(yp, gp, gxp, b, e, scale);
      });
    });
    return {gx, torch::Tensor(), torch::Tensor()};
  }
};


}  // namespace

uint64_t next_dropout_seed() {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get<at::CPUGeneratorImpl>()->random64();
}

torch::Tensor dropout_keep_mask(at::IntArrayRef shape, double p, uint64_t seed) {
  check_p(p);
  torch::Tensor m = torch::empty(shape, torch::kUInt8);
  uint8_t* mp = m.data_ptr<uint8_t>();
  const uint32_t thr = drop_threshold(p);
  at::parallel_for(0, m.numel(), kGrain,
                   [&](int64_t b, int64_t e) { keep_mask_u8(mp, b, e, seed, thr); });
  return m.to(torch::kBool);
}

torch::Tensor hash_dropout_seeded(const torch::Tensor& x, double p, uint64_t seed) {
  check_p(p);
  if (p == 0.0) return x;
  if (!fast_path(x)) return torch::dropout(x, p, /*train=*/true);
  return DropoutFn::apply(x, p, seed_bits(seed));
}

torch::Tensor hash_dropout(const torch::Tensor& x, double p, bool training) {
  check_p(p);
  if (!training || p == 0.0) return x;
  if (!fast_path(x)) return torch::dropout(x, p, /*train=*/true);
  return hash_dropout_seeded(x, p, next_dropout_seed());
}

torch::Tensor relu_dropout_seeded(const torch::Tensor& x, double p, uint64_t seed) {
  check_p(p);
  if (p == 0.0) return torch::relu(x);
  if (!fast_path(x)) return torch::dropout(torch::relu(x), p, /*train=*/true);
  return ReluDropoutFn::apply(x, p, seed_bits(seed));
}

torch::Tensor relu_dropout(const torch::Tensor& x, double p, bool training) {
  check_p(p);
  if (!training || p == 0.0) return torch::relu(x);
  if (!fast_path(x)) return torch::dropout(torch::relu(x), p, /*train=*/true);
  return relu_dropout_seeded(x, p, next_dropout_seed());
}

}  // namespace liftkit::models
