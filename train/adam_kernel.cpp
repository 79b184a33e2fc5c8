// The fused Adam loop (see adam_kernel.h), vectorised: AVX-512 / AVX2 clones (core/simd.h).
// This file is compiled with -fno-math-errno, so that std::sqrt vectorises, and with
// -ffp-contract=off (train/CMakeLists.txt). Vector sqrt and division round as the scalar
// ones do and nothing is fused into an FMA, so the result does not depend on which clone
// runs. No torch include: the flags would not match the precompiled header.
#include "train/adam_kernel.h"

#include <algorithm>
#include <cmath>

#include "core/simd.h"

namespace liftkit::train::detail {
namespace {

template <bool kAmsgrad, bool kDecay>
__attribute__((always_inline)) inline void adam_loop(float* __restrict pp, const float* __restrict gp,
                                                     float* __restrict mp, float* __restrict vp,
                                                     float* __restrict vmax, int64_t begin, int64_t end,
                                                     const AdamScalars& k) {
  for (int64_t i = begin; i < end; ++i) {
    const float g = kDecay ? gp[i] + k.decay * pp[i] : gp[i];
    const float m = k.b1 * mp[i] + k.one_b1 * g;
    float v = k.b2 * vp[i] + k.one_b2 * g * g;
    mp[i] = m;
    vp[i] = v;
    if (kAmsgrad) {
      v = std::max(vmax[i], v);
      vmax[i] = v;
    }
    pp[i] -= k.step_size * m / (std::sqrt(v) * k.inv_sqrt_bias2 + k.eps);
  }
}

}  // namespace

LIFTKIT_SIMD_CLONES void adam_range(float* pp, const float* gp, float* mp, float* vp, float* vmax,
                                    int64_t begin, int64_t end, const AdamScalars& k) {
  const bool decay = k.decay != 0.0f;
  if (vmax != nullptr)
    decay ? adam_loop<true, true>(pp, gp, mp, vp, vmax, begin, end, k)
          : adam_loop<true, false>(pp, gp, mp, vp, vmax, begin, end, k);
  else
    decay ? adam_loop<false, true>(pp, gp, mp, vp, vmax, begin, end, k)
          : adam_loop<false, false>(pp, gp, mp, vp, vmax, begin, end, k);
}

}  // namespace liftkit::train::detail
