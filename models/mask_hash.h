// Private to models/: the counter-based mask hash and the helpers shared by the dropout,
// fused batch-norm and frame attention layer kernels (dropout.cpp, fused_bn.cpp,
// node_mixing.cpp). Not a public header.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>

#include <torch/torch.h>

#include "core/simd.h"

namespace liftkit::models::detail {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// Elements per parallel chunk: large enough that thread hand-off (~µs) is noise.
inline constexpr int64_t kGrain = 1 << 15;

// Two rounds of murmur3's 32-bit finaliser over a Weyl sequence of the index: bijective
// with full avalanche, so neighbouring elements and neighbouring seeds give unrelated
// masks. 32-bit multiplies keep it to single vector instructions with AVX2 and AVX-512F
// (one core, [9216, 1024] floats: 6-10 ms with AVX-512, ~13 ms with AVX2, ~30 ms SSE2).
__attribute__((always_inline)) inline uint32_t fmix32(uint32_t h) {
  h ^= h >> 16;
  h *= 0x85EBCA6Bu;
  h ^= h >> 13;
  h *= 0xC2B2AE35u;
  return h ^ (h >> 16);
}
__attribute__((always_inline)) inline uint32_t mask_hash(uint64_t seed, uint64_t i) {
  const uint32_t lo = static_cast<uint32_t>(i), hi = static_cast<uint32_t>(i >> 32);
  const uint32_t h = fmix32(lo * 0x9E3779B1u + static_cast<uint32_t>(seed));
  return fmix32(h ^ static_cast<uint32_t>(seed >> 32) ^ (hi * 0x27D4EB2Fu));
}

// Drop element i when its hash falls below this: P(drop) = threshold / 2^32 ~ p.
inline uint32_t drop_threshold(double p) {
  const double t = std::floor(p * 4294967296.0);
  return t >= 4294967295.0 ? 0xFFFFFFFFu : static_cast<uint32_t>(t);
}

// Element i's dropout factor: scale where the mask keeps it, 0 where it drops it. Every
// kernel that applies relu_dropout_seeded's mask (dropout.cpp, fused_bn.cpp and the frame
// attention layer in node_mixing.cpp) takes it from here, so the masks are the same.
template <typename T>
__attribute__((always_inline)) inline T keep_factor(uint64_t seed, uint64_t i, uint32_t threshold, T scale) {
  return mask_hash(seed, i) >= threshold ? scale : T(0);
}
// max(v, 0) as a select, the ReLU of those kernels.
template <typename T>
__attribute__((always_inline)) inline T relu_of(T v) {
  return v > T(0) ? v : T(0);
}

// The kernels are compiled for AVX-512, AVX2 and baseline x86-64 (SSE2, no vector 32-bit
// multiply) by LIFTKIT_SIMD_CLONES (core/simd.h). The kernel loops in dropout.cpp and
// fused_bn.cpp are written without branches (selects only), else GCC will not vectorise them.

// The hand-written kernels cover CPU float, double and bfloat16 (train.precision = bf16:
// read and written as bf16, computed in float); anything else takes ATen's path.
inline bool fast_path(const torch::Tensor& x) {
  return x.device().is_cpu() && (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kDouble ||
                                 x.scalar_type() == torch::kBFloat16);
}

// ---- bfloat16 storage -------------------------------------------------------------
// The kernels see bf16 as its raw bits (uint16_t) and convert with integer operations that
// GCC vectorises (c10::BFloat16's conversions do not vectorise). Storage type S, compute
// type Compute<S>: float for bf16, S itself for float and double.
using Bf16Bits = uint16_t;
template <typename S>
struct ComputeOf {
  using type = S;
};
template <>
struct ComputeOf<Bf16Bits> {
  using type = float;
};
template <typename S>
using Compute = typename ComputeOf<S>::type;

__attribute__((always_inline)) inline float load(Bf16Bits h) {
  const uint32_t u = static_cast<uint32_t>(h) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}
__attribute__((always_inline)) inline float load(float f) { return f; }
__attribute__((always_inline)) inline double load(double d) { return d; }

// Round to nearest even, as c10::BFloat16 does; NaN stays a (quiet) NaN.
__attribute__((always_inline)) inline Bf16Bits to_bf16(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  const uint32_t rounded = (u + 0x7FFFu + ((u >> 16) & 1u)) >> 16;
  return static_cast<Bf16Bits>((u & 0x7FFFFFFFu) > 0x7F800000u ? (u >> 16) | 0x40u : rounded);
}
template <typename S>
__attribute__((always_inline)) inline S store(Compute<S> v) {
  if constexpr (std::is_same_v<S, Bf16Bits>)
    return to_bf16(v);
  else
    return v;
}

// Calls body(S{}) with the storage type of `type`: float, double or Bf16Bits.
template <typename Body>
void dispatch_storage(torch::ScalarType type, const char* what, const Body& body) {
  switch (type) {
    case torch::kFloat: body(float{}); break;
    case torch::kDouble: body(double{}); break;
    case torch::kBFloat16: body(Bf16Bits{}); break;
    default: TORCH_CHECK(false, what, ": expected float, double or bfloat16, got ", type);
  }
}
// t's data as storage type S (the caller has dispatched on t's dtype).
template <typename S>
S* data_as(const torch::Tensor& t) {
  return static_cast<S*>(t.data_ptr());
}
// The dtype the kernels compute (and keep parameters-sized results) in for storage `type`.
inline torch::ScalarType compute_type(torch::ScalarType type) {
  return type == torch::kBFloat16 ? torch::kFloat : type;
}

// LIFTKIT_CLONE_DISPATCH(NAME) defines run_NAME<S>(args...) for a kernel written once as the
// always-inline template NAME<S> and compiled by LIFTKIT_SIMD_CLONES as NAME_f (float) and,
// where its file declares one, NAME_bf (bf16 storage): float and bf16 go to the clones,
// double (the tests' finite differences) to the template itself.
#define LIFTKIT_CLONE_DISPATCH(NAME)                                            \
  template <typename S, typename... A>                                          \
  void run_##NAME(A... args) {                                                  \
    if constexpr (std::is_same_v<S, float>)                                     \
      NAME##_f(args...);                                                        \
    else if constexpr (std::is_same_v<S, ::liftkit::models::detail::Bf16Bits>)  \
      NAME##_bf(args...);                                                       \
    else                                                                        \
      NAME<S>(args...);                                                         \
  }

// The seed travels through IValue as int64; the bits are what matter.
inline int64_t seed_bits(uint64_t s) { return static_cast<int64_t>(s); }

inline void check_p(double p) {
  TORCH_CHECK(p >= 0.0 && p < 1.0, "dropout probability must be in [0, 1), got ", p);
}

}  // namespace liftkit::models::detail
