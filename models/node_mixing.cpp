// mix_nodes: out[n] = M[n] x[n] for many tiny graphs (V = 3..17 nodes, C = 64..1024
// channels). ATen's bmm makes one BLAS call per graph here: measured ~0.5 s per training
// step of a 64-channel gcn_attention (6,912 graphs x 8 layers), against a few ms for these
// loops, which are axpys and dots over the contiguous channel axis.
#include <ATen/Parallel.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>
#include <type_traits>
#include <vector>

#include "core/error.h"
#include "models/layers.h"
#include "models/mask_hash.h"
#include "models/simd16.h"

namespace liftkit::models {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;
using detail::check_p;
using detail::drop_threshold;
using detail::kGrain;
using detail::keep_factor;
using detail::relu_of;
using detail::seed_bits;
using detail::Simd16;
using detail::transpose16;

// a . b over c elements with 16 independent partial sums, so that the compiler vectorises it
// without reassociating one float sum (which it may not do without -ffast-math).
template <typename T>
__attribute__((always_inline)) inline T dot(const T* a, const T* b, int64_t c) {
  constexpr int kLanes = 16;
  T acc[kLanes] = {};
  int64_t k = 0;
  for (; k + kLanes <= c; k += kLanes)
    for (int l = 0; l < kLanes; ++l) acc[l] += a[k + l] * b[k + l];
  T sum = T(0);
  for (int l = 0; l < kLanes; ++l) sum += acc[l];
  for (; k < c; ++k) sum += a[k] * b[k];
  return sum;
}

// out[q] = a . b_q for q = 0..3: four dot() at once, bit for bit (the same 16 lanes, summed in
// the same order, then the same tail), a's loads shared by the four (dot alone makes two
// loads per multiply-add, which bounded the backward's V^2 dots).
template <typename T>
__attribute__((always_inline)) inline void dot4(const T* a, const T* const* b, int64_t c, T* out) {
  typedef typename Simd16<T>::V V;
  V s0 = {}, s1 = {}, s2 = {}, s3 = {};
  int64_t k = 0;
  for (; k + 16 <= c; k += 16) {
    const V av = *reinterpret_cast<const V*>(a + k);
    s0 += av * *reinterpret_cast<const V*>(b[0] + k);
    s1 += av * *reinterpret_cast<const V*>(b[1] + k);
    s2 += av * *reinterpret_cast<const V*>(b[2] + k);
    s3 += av * *reinterpret_cast<const V*>(b[3] + k);
  }
  T r0 = T(0), r1 = T(0), r2 = T(0), r3 = T(0);
  for (int l = 0; l < 16; ++l) {
    r0 += s0[l];
    r1 += s1[l];
    r2 += s2[l];
    r3 += s3[l];
  }
  for (; k < c; ++k) {
    r0 += a[k] * b[0][k];
    r1 += a[k] * b[1][k];
    r2 += a[k] * b[2][k];
    r3 += a[k] * b[3][k];
  }
  out[0] = r0;
  out[1] = r1;
  out[2] = r2;
  out[3] = r3;
}

// out[q] = sum of the 16 lanes of a[q], q = 0..15, as one vector: a tree of lane-halving
// shuffles and adds (4 levels, 30 shuffles and 15 adds for 16 sums), where summing each
// vector's lanes one by one takes 15 dependent scalar adds per sum. Per sum the lanes are
// added pairwise: l_i + l_(i+8) first, then those 4 apart, 2 apart, 1 apart.
template <typename T>
__attribute__((always_inline)) inline void lane_sums16(const typename Simd16<T>::V* a, T* out) {
  typedef typename Simd16<T>::M M;
  // Level k joins vectors of 16 / 2^k sums' 2^k partials each, in pairs, into vectors of
  // twice the sums, each partial the sum of two.
  const M lo[4] = {{0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23},
                   {0, 1, 2, 3, 8, 9, 10, 11, 16, 17, 18, 19, 24, 25, 26, 27},
                   {0, 1, 4, 5, 8, 9, 12, 13, 16, 17, 20, 21, 24, 25, 28, 29},
                   {0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30}};
  const M hi[4] = {{8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31},
                   {4, 5, 6, 7, 12, 13, 14, 15, 20, 21, 22, 23, 28, 29, 30, 31},
                   {2, 3, 6, 7, 10, 11, 14, 15, 18, 19, 22, 23, 26, 27, 30, 31},
                   {1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31}};
  typename Simd16<T>::V x[16];
  for (int q = 0; q < 16; ++q) x[q] = a[q];
  for (int k = 0, n = 16; k < 4; ++k, n /= 2)
    for (int p = 0; p < n / 2; ++p)
      x[p] = __builtin_shuffle(x[2 * p], x[2 * p + 1], lo[k]) + __builtin_shuffle(x[2 * p], x[2 * p + 1], hi[k]);
  *reinterpret_cast<typename Simd16<T>::V*>(out) = x[0];
}

// out[q] = a . b_q for the 16 rows b_q = b + q * stride, q = 0..15: 16 partial-sum vectors
// in registers over the channels (one load of a for 16 multiply-adds), their lanes summed
// by lane_sums16, then the last c % 16 channels in order.
template <typename T>
__attribute__((always_inline)) inline void dots16(const T* a, const T* b, int64_t stride, int64_t c, T* out) {
  typedef typename Simd16<T>::V V;
  V s[16] = {};
  int64_t k = 0;
  for (; k + 16 <= c; k += 16) {
    const V av = *reinterpret_cast<const V*>(a + k);
    for (int q = 0; q < 16; ++q) s[q] += av * *reinterpret_cast<const V*>(b + q * stride + k);
  }
  lane_sums16<T>(s, out);
  for (; k < c; ++k)
    for (int q = 0; q < 16; ++q) out[q] += a[k] * b[q * stride + k];
}

// o = init + sum_j w[j * ws] * rows_j over c channels, where init = g * xi (g non-null) or 0,
// the j in order: per element the same multiplications and additions, in the same order,
// as accumulating o += w_j * rows_j in memory, but on blocks of 4 vectors of channels held in
// registers (GCC vector extensions; the loops over the accumulator array are unrolled, which
// keeps it in registers, where an array indexed in a loop stayed on the stack), so o is
// stored once instead of read and written V times: those stores bounded the axpy form.
// R outputs at once (R = 1 or 4): output q has the weights w + q * wq, the self term
// xi + q * c and the row o + q * c, and each block of rows_j is loaded once for all R. With
// one output its 4 sums' additions wait on each other's latency; 4 outputs' 16 sums keep
// the adders busy (stop 40, a throwaway timing of the forward's mixing over 1,024-27,648
// graphs: 1.4-2.3x at V = 17 and 64-512 channels). Every output's bits are the same for
// either R.
template <int R, typename T>
__attribute__((always_inline)) inline void weighted_sum_rows(const T* w, int64_t wq, int64_t ws, const T* rows,
                                                             int64_t v, int64_t c, const T* g, const T* xi, T* o) {
  // Unaligned, aliasing vector views of T (how GCC's own intrinsics headers load and store).
  typedef T V __attribute__((vector_size(64), aligned(sizeof(T)), may_alias));
  constexpr int64_t kLanes = 64 / sizeof(T), kBlock = 4 * kLanes;
  int64_t k0 = 0;
  for (; k0 + kBlock <= c; k0 += kBlock) {
    V a[R][4];
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q) {
      if (g) {
        const V *gv = reinterpret_cast<const V*>(g + k0), *xv = reinterpret_cast<const V*>(xi + q * c + k0);
        a[q][0] = gv[0] * xv[0];
        a[q][1] = gv[1] * xv[1];
        a[q][2] = gv[2] * xv[2];
        a[q][3] = gv[3] * xv[3];
      } else {
        a[q][0] = a[q][1] = a[q][2] = a[q][3] = V{};
      }
    }
    for (int64_t j = 0; j < v; ++j) {
      const V* r = reinterpret_cast<const V*>(rows + j * c + k0);
      const V r0 = r[0], r1 = r[1], r2 = r[2], r3 = r[3];
#pragma GCC unroll 4
      for (int q = 0; q < R; ++q) {
        const T wj = w[q * wq + j * ws];
        a[q][0] += wj * r0;
        a[q][1] += wj * r1;
        a[q][2] += wj * r2;
        a[q][3] += wj * r3;
      }
    }
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q) {
      V* ov = reinterpret_cast<V*>(o + q * c + k0);
      ov[0] = a[q][0];
      ov[1] = a[q][1];
      ov[2] = a[q][2];
      ov[3] = a[q][3];
    }
  }
  for (; k0 + kLanes <= c; k0 += kLanes) {  // then one vector at a time
    V a[R];
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q)
      a[q] = g ? *reinterpret_cast<const V*>(g + k0) * *reinterpret_cast<const V*>(xi + q * c + k0) : V{};
    for (int64_t j = 0; j < v; ++j) {
      const V r = *reinterpret_cast<const V*>(rows + j * c + k0);
#pragma GCC unroll 4
      for (int q = 0; q < R; ++q) a[q] += w[q * wq + j * ws] * r;
    }
#pragma GCC unroll 4
    for (int q = 0; q < R; ++q) *reinterpret_cast<V*>(o + q * c + k0) = a[q];
  }
  // The last < kLanes channels accumulated in memory (the same order again), which GCC
  // vectorises over the channels where a per-channel sum over j would stay scalar.
  const int64_t rest = c - k0;
  if (rest == 0) return;
  for (int q = 0; q < R; ++q) {
    T* ot = o + q * c + k0;
    if (g) {
      const T* xq = xi + q * c + k0;
      for (int64_t k = 0; k < rest; ++k) ot[k] = g[k0 + k] * xq[k];
    } else {
      for (int64_t k = 0; k < rest; ++k) ot[k] = T(0);
    }
    for (int64_t j = 0; j < v; ++j) {
      const T wj = w[q * wq + j * ws];
      const T* r = rows + j * c + k0;
      for (int64_t k = 0; k < rest; ++k) ot[k] += wj * r[k];
    }
  }
}

// mix_nodes_scaled, per graph: y = s * x (s: [V, C], or x itself when s is null), then
// out_i = sum_j M_ij y_j + g * x_i (g: [C], or no self term when null). y: scratch [V, C].
// With bn_a (inference only): then out_i = relu(out_i * bn_a_i + bn_b_i), bn_a/bn_b [V, C]
// (bn_stride = C) or [C] (bn_stride = 0).
template <typename T>
__attribute__((always_inline)) inline void scaled_forward_graph(const T* mn, const T* xn, const T* s, const T* g,
                                                                const T* bn_a, const T* bn_b, int64_t bn_stride,
                                                                T* on, T* y, int64_t v, int64_t c) {
  const T* yn = xn;
  if (s) {
    for (int64_t k = 0; k < v * c; ++k) y[k] = s[k] * xn[k];
    yn = y;
  }
  // Outputs i0..i1 - 1 through the BN and ReLU while they are in cache.
  auto bn_relu = [&](int64_t i0, int64_t i1) __attribute__((always_inline)) {
    for (int64_t i = i0; i < i1; ++i) {
      T* o = on + i * c;
      const T* ai = bn_a + i * bn_stride;
      const T* bi = bn_b + i * bn_stride;
      for (int64_t k = 0; k < c; ++k) o[k] = std::max(o[k] * ai[k] + bi[k], T(0));
    }
  };
  int64_t i = 0;
  for (; i + 4 <= v; i += 4) {  // 4 outputs at a time (weighted_sum_rows), then one by one
    weighted_sum_rows<4>(mn + i * v, v, 1, yn, v, c, g, xn + i * c, on + i * c);
    if (bn_a) bn_relu(i, i + 4);
  }
  for (; i < v; ++i) {
    weighted_sum_rows<1>(mn + i * v, v, 1, yn, v, c, g, xn + i * c, on + i * c);
    if (bn_a) bn_relu(i, i + 1);
  }
}

template <typename T>
__attribute__((always_inline)) inline void scaled_forward(const T* m, int64_t m_stride, const T* x, const T* s,
                                                          const T* g, const T* bn_a, const T* bn_b,
                                                          int64_t bn_stride, T* out, T* y, int64_t n0, int64_t n1,
                                                          int64_t v, int64_t c) {
  for (int64_t n = n0; n < n1; ++n)
    scaled_forward_graph(m + n * m_stride, x + n * v * c, s, g, bn_a, bn_b, bn_stride, out + n * v * c, y, v, c);
}

// gm_ij = grad_i . y_j for one graph ([V, C] each): 16 nodes j at a time (dots16), the
// nodes past the last 16 as 16 nodes i at a time against each j (a . b = b . a, bit for
// bit), and the corner past both one dot at a time; under 16 nodes, 4 nodes j at a time.
template <typename T>
__attribute__((always_inline)) inline void grad_dots(const T* gn, const T* yn, T* gmn, int64_t v, int64_t c) {
  if (v < 16) {  // four nodes j at a time (dot4)
    for (int64_t i = 0; i < v; ++i) {
      const T* gi = gn + i * c;
      int64_t j = 0;
      for (; j + 4 <= v; j += 4) {
        const T* ys[4] = {yn + j * c, yn + (j + 1) * c, yn + (j + 2) * c, yn + (j + 3) * c};
        dot4(gi, ys, c, gmn + i * v + j);
      }
      for (; j < v; ++j) gmn[i * v + j] = dot(gi, yn + j * c, c);
    }
    return;
  }
  const int64_t v16 = v / 16 * 16;
  T col[16];
  for (int64_t i = 0; i < v; ++i)
    for (int64_t j = 0; j < v16; j += 16) dots16(gn + i * c, yn + j * c, c, c, gmn + i * v + j);
  for (int64_t j = v16; j < v; ++j) {
    for (int64_t i = 0; i < v16; i += 16) {
      dots16(yn + j * c, gn + i * c, c, c, col);
      for (int q = 0; q < 16; ++q) gmn[(i + q) * v + j] = col[q];
    }
    for (int64_t i = v16; i < v; ++i) gmn[i * v + j] = dot(gn + i * c, yn + j * c, c);
  }
}

// Its backward for graphs n0..n1, with h = M^T grad (scratch [V, C]):
// grad_x_j = s_j * h_j + g * grad_j; grad_M_ij = grad_i . y_j; and, summed into this chunk's
// accumulators, grad_s_j += h_j * x_j ([V, C]) and grad_g += sum_i grad_i * x_i ([C]).
template <typename T>
__attribute__((always_inline)) inline void scaled_backward_graph(const T* mn, const T* xn, const T* s, const T* g,
                                                                 const T* gn, T* gxn, T* gmn, T* gs_acc, T* gg_acc,
                                                                 T* y, T* h, int64_t v, int64_t c) {
  const T* yn = xn;
  if (s) {
    for (int64_t k = 0; k < v * c; ++k) y[k] = s[k] * xn[k];
    yn = y;
  }
  T* hn = s ? h : gxn;  // without a scale, grad_x is h itself
  // h_j = sum_i M_ij grad_i: column j of M as the weights.
  // (One output at a time: 4 at a time was no faster here, where the first pass over the
  // graph's cold z and grad bounds the backward; stop 40.)
  for (int64_t j = 0; j < v; ++j) weighted_sum_rows<1, T>(mn + j, 0, v, gn, v, c, nullptr, nullptr, hn + j * c);
  grad_dots(gn, yn, gmn, v, c);
  if (s) {
    for (int64_t k = 0; k < v * c; ++k) {
      gxn[k] = s[k] * h[k];
      gs_acc[k] += h[k] * xn[k];
    }
  }
  if (g) {
    for (int64_t i = 0; i < v; ++i) {
      const T* gi = gn + i * c;
      const T* xi = xn + i * c;
      T* gxi = gxn + i * c;
      for (int64_t k = 0; k < c; ++k) {
        gxi[k] += g[k] * gi[k];
        gg_acc[k] += gi[k] * xi[k];
      }
    }
  }
}

template <typename T>
__attribute__((always_inline)) inline void scaled_backward(const T* m, int64_t m_stride, const T* x, const T* s,
                                                           const T* g, const T* grad, T* gx, T* gm, T* gs_acc,
                                                           T* gg_acc, T* y, T* h, int64_t n0, int64_t n1,
                                                           int64_t v, int64_t c) {
  for (int64_t n = n0; n < n1; ++n)
    scaled_backward_graph(m + n * m_stride, x + n * v * c, s, g, grad + n * v * c, gx + n * v * c, gm + n * v * v,
                          gs_acc, gg_acc, y, h, v, c);
}

LIFTKIT_SIMD_CLONES void scaled_forward_f(const float* m, int64_t ms, const float* x, const float* s, const float* g,
                                          const float* a, const float* b, int64_t bs, float* o, float* y, int64_t n0,
                                          int64_t n1, int64_t v, int64_t c) {
  scaled_forward<float>(m, ms, x, s, g, a, b, bs, o, y, n0, n1, v, c);
}
LIFTKIT_SIMD_CLONES void scaled_backward_f(const float* m, int64_t ms, const float* x, const float* s,
                                           const float* g, const float* grad, float* gx, float* gm, float* gs,
                                           float* gg, float* y, float* h, int64_t n0, int64_t n1, int64_t v,
                                           int64_t c) {
  scaled_backward<float>(m, ms, x, s, g, grad, gx, gm, gs, gg, y, h, n0, n1, v, c);
}
void scaled_forward_any(const float* m, int64_t ms, const float* x, const float* s, const float* g, const float* a,
                        const float* b, int64_t bs, float* o, float* y, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  scaled_forward_f(m, ms, x, s, g, a, b, bs, o, y, n0, n1, v, c);
}
void scaled_forward_any(const double* m, int64_t ms, const double* x, const double* s, const double* g,
                        const double* a, const double* b, int64_t bs, double* o, double* y, int64_t n0, int64_t n1,
                        int64_t v, int64_t c) {
  scaled_forward<double>(m, ms, x, s, g, a, b, bs, o, y, n0, n1, v, c);
}
void scaled_backward_any(const float* m, int64_t ms, const float* x, const float* s, const float* g,
                         const float* grad, float* gx, float* gm, float* gs, float* gg, float* y, float* h,
                         int64_t n0, int64_t n1, int64_t v, int64_t c) {
  scaled_backward_f(m, ms, x, s, g, grad, gx, gm, gs, gg, y, h, n0, n1, v, c);
}
void scaled_backward_any(const double* m, int64_t ms, const double* x, const double* s, const double* g,
                         const double* grad, double* gx, double* gm, double* gs, double* gg, double* y, double* h,
                         int64_t n0, int64_t n1, int64_t v, int64_t c) {
  scaled_backward<double>(m, ms, x, s, g, grad, gx, gm, gs, gg, y, h, n0, n1, v, c);
}

// Graphs per parallel task: enough work (~V^2 C each) to amortise the task.
int64_t grain(int64_t v, int64_t c) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(1, v * v * c)); }

// The backward's sums over graphs (grad_s, grad_g) go into one accumulator per chunk of
// graphs, added in chunk order: a fixed number of chunks for a given N, so the result does
// not depend on the thread count or on which thread ran which chunk.
int64_t reduction_chunks(int64_t n) { return std::max<int64_t>(1, std::min<int64_t>(n, 64)); }

// The backwards' loop: body(k, n0, n1, scratch) for each chunk k of reduction_chunks(n), graphs
// n0..n1, in parallel over the chunks, with `scratch_size` elements of T per task.
template <typename T, typename Body>
void for_each_reduction_chunk(int64_t n, int64_t scratch_size, const Body& body) {
  const int64_t chunks = reduction_chunks(n), per_chunk = (n + chunks - 1) / chunks;
  at::parallel_for(0, chunks, 1, [&](int64_t k0, int64_t k1) {
    std::vector<T> scratch(static_cast<size_t>(scratch_size));
    for (int64_t k = k0; k < k1; ++k) {
      const int64_t n0 = std::min(n, k * per_chunk), n1 = std::min(n, n0 + per_chunk);
      body(k, n0, n1, scratch.data());
    }
  });
}

// The forward over all graphs; s, g, a, b empty ([0]) when absent. a, b: [V, C] or [C].
torch::Tensor run_scaled_forward(const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& s,
                                 const torch::Tensor& g, const torch::Tensor& a, const torch::Tensor& b) {
  const bool has_s = s.numel() > 0, has_g = g.numel() > 0, has_a = a.numel() > 0;
  const int64_t n = x.size(0), v = x.size(1), c = x.size(2);
  const int64_t ms = m.dim() == 2 ? 0 : v * v;
  const int64_t bs = has_a && a.dim() == 2 ? c : 0;
  torch::Tensor out = torch::empty_like(x);
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "mix_nodes_scaled", [&] {
    const scalar_t* mp = m.data_ptr<scalar_t>();
    const scalar_t* xp = x.data_ptr<scalar_t>();
    const scalar_t* sp = has_s ? s.data_ptr<scalar_t>() : nullptr;
    const scalar_t* gp = has_g ? g.data_ptr<scalar_t>() : nullptr;
    const scalar_t* ap = has_a ? a.data_ptr<scalar_t>() : nullptr;
    const scalar_t* bp = has_a ? b.data_ptr<scalar_t>() : nullptr;
    scalar_t* op = out.data_ptr<scalar_t>();
    at::parallel_for(0, n, grain(v, c), [&](int64_t n0, int64_t n1) {
      std::vector<scalar_t> y(sp ? static_cast<size_t>(v * c) : 0);
      scaled_forward_any(mp, ms, xp, sp, gp, ap, bp, bs, op, y.data(), n0, n1, v, c);
    });
  });
  return out;
}

struct MixNodesScaledFn : public torch::autograd::Function<MixNodesScaledFn> {
  // s, g: empty ([0]) when absent (autograd's inputs may not be undefined); no gradient then.
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& m, const torch::Tensor& x,
                               const torch::Tensor& s, const torch::Tensor& g) {
    ctx->save_for_backward({m, x, s, g});
    const torch::Tensor none = torch::empty({0}, x.options());
    return run_scaled_forward(m, x, s, g, none, none);
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &m = saved[0], &x = saved[1], &s = saved[2], &g = saved[3];
    const bool has_s = s.numel() > 0, has_g = g.numel() > 0;
    const torch::Tensor grad = grads[0].contiguous();
    const int64_t n = x.size(0), v = x.size(1), c = x.size(2);
    const int64_t ms = m.dim() == 2 ? 0 : v * v;
    const int64_t chunks = reduction_chunks(n);
    torch::Tensor gx = torch::empty_like(x);
    torch::Tensor gm = torch::empty({n, v, v}, x.options());
    torch::Tensor gs = has_s ? torch::zeros({chunks, v, c}, x.options()) : torch::Tensor();
    torch::Tensor gg = has_g ? torch::zeros({chunks, c}, x.options()) : torch::Tensor();
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "mix_nodes_scaled_backward", [&] {
      const scalar_t* mp = m.data_ptr<scalar_t>();
      const scalar_t* xp = x.data_ptr<scalar_t>();
      const scalar_t* sp = has_s ? s.data_ptr<scalar_t>() : nullptr;
      const scalar_t* gp = has_g ? g.data_ptr<scalar_t>() : nullptr;
      const scalar_t* dp = grad.data_ptr<scalar_t>();
      scalar_t* gxp = gx.data_ptr<scalar_t>();
      scalar_t* gmp = gm.data_ptr<scalar_t>();
      scalar_t* gsp = has_s ? gs.data_ptr<scalar_t>() : nullptr;
      scalar_t* ggp = has_g ? gg.data_ptr<scalar_t>() : nullptr;
      // Scratch y and h, [V, C] each, where there is a node scale.
      for_each_reduction_chunk<scalar_t>(n, sp ? 2 * v * c : 0, [&](int64_t k, int64_t n0, int64_t n1, scalar_t* y) {
        scaled_backward_any(mp, ms, xp, sp, gp, dp, gxp, gmp, gsp ? gsp + k * v * c : nullptr,
                            ggp ? ggp + k * c : nullptr, y, sp ? y + v * c : nullptr, n0, n1, v, c);
      });
    });
    return {m.dim() == 2 ? gm.sum(0) : gm, gx, has_s ? gs.sum(0) : torch::Tensor(),
            has_g ? gg.sum(0) : torch::Tensor()};
  }
};

// ---- The whole graph conv after z = x W (graph_conv_fused) ----------------------------
// Per graph: the logits Atten + IntrinA + A and their softmax M, then the mixing above; the
// backward goes from the mixing's gradient of M through both softmaxes and the LeakyReLU
// to the scores, whose gradient joins grad_z in the same pass (autograd would write it as
// an [N, V, C] outer product and add it to the mixing's).

// Graph conv terms; null pointers are terms that are off.
template <typename T>
struct GraphTerms {
  const T* al = nullptr;    // a[0:C]: the receiving joint's half of the attention vector
  const T* ar = nullptr;    // a[C:2C]: the sending joint's
  const T* intr = nullptr;  // IntrinA [V, V]
  const T* adj = nullptr;   // A [V, V]
  T slope = T(0.2);         // LeakyReLU's negative slope
  bool att_softmax = true;   // Atten = softmax_j(e), else the raw scores e
  bool intr_scales = false;  // logits Atten * IntrinA (frame-field attention), else their sum
  // The attention term per graph, [N, V^2 + 2V]: Atten, then the scores' halves a_l . z_i
  // and a_r . z_i. Forward: written here when non-null (a backward is to come); backward:
  // read from here (with attention on, the forward kept it).
  T* att_keep = nullptr;
  const T* att_kept = nullptr;
};
// Elements of GraphTerms' att_keep / att_kept per graph.
int64_t attention_kept_size(int64_t v) { return v * v + 2 * v; }

// exp(x) for x <= 0 (a softmax's x - max), in arithmetic that GCC can vectorise, where a
// call to std::exp per element cannot be: Cody-Waite reduction to r in [-ln2/2, ln2/2],
// Cephes' expf polynomial, 2^n from the exponent bits. Within 1 ulp of exp (checked in
// numpy on 2M points of [-87, 0]); below -87 (exp < 1.7e-38) it returns exp(-87).
__attribute__((always_inline)) inline float exp_nonpositive(float x) {
  x = std::max(x, -87.0f);
  constexpr float kRound = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer
  const float n = (x * 1.44269504088896341f + kRound) - kRound;
  const float r = (x - n * 0.693359375f) - n * -2.12194440e-4f;
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * (r * r) + r + 1.0f;
  const int32_t bits = (static_cast<int32_t>(n) + 127) * (1 << 23);
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}
__attribute__((always_inline)) inline double exp_nonpositive(double x) { return std::exp(x); }  // tests

template <typename T>
__attribute__((always_inline)) inline void softmax_row(T* r, int64_t v) {
  T mx = r[0];
  for (int64_t j = 1; j < v; ++j) mx = std::max(mx, r[j]);
  for (int64_t j = 0; j < v; ++j) r[j] = exp_nonpositive(r[j] - mx);
  T sum = T(0);
  for (int64_t j = 0; j < v; ++j) sum += r[j];
  const T inv = T(1) / sum;
  for (int64_t j = 0; j < v; ++j) r[j] *= inv;
}

// The gradient through a row softmax p, in place in g: g = p * (g - sum_j p_j g_j).
template <typename T>
__attribute__((always_inline)) inline void softmax_row_backward(const T* p, T* g, int64_t v) {
  T dotp = T(0);
  for (int64_t j = 0; j < v; ++j) dotp += p[j] * g[j];
  for (int64_t j = 0; j < v; ++j) g[j] = p[j] * (g[j] - dotp);
}

// softmax_row / softmax_row_backward on every row of an [V, V] matrix, 16 rows at a time
// with the rows in a vector's lanes (tr: scratch [V, 16] per operand, the 16 rows
// transposed), so that each row's max, sum and dot run across rows in vectors instead of
// each in its own scalar chain over j. Per row the same operations in the same order: the
// same bits. The rows past the last 16 go row by row.
// The first 16 columns (v >= 16 here) by transpose16, the rest one element at a time.
template <typename T>
__attribute__((always_inline)) inline void rows_to_lanes(const T* m, int64_t v, int64_t i0, T* tr) {
  typename Simd16<T>::V x[16];
  for (int64_t l = 0; l < 16; ++l) x[l] = *reinterpret_cast<const typename Simd16<T>::V*>(m + (i0 + l) * v);
  transpose16<T>(x);
  for (int64_t j = 0; j < 16; ++j) *reinterpret_cast<typename Simd16<T>::V*>(tr + j * 16) = x[j];
  for (int64_t l = 0; l < 16; ++l)
    for (int64_t j = 16; j < v; ++j) tr[j * 16 + l] = m[(i0 + l) * v + j];
}
template <typename T>
__attribute__((always_inline)) inline void lanes_to_rows(const T* tr, int64_t v, int64_t i0, T* m) {
  typename Simd16<T>::V x[16];
  for (int64_t j = 0; j < 16; ++j) x[j] = *reinterpret_cast<const typename Simd16<T>::V*>(tr + j * 16);
  transpose16<T>(x);
  for (int64_t l = 0; l < 16; ++l) *reinterpret_cast<typename Simd16<T>::V*>(m + (i0 + l) * v) = x[l];
  for (int64_t l = 0; l < 16; ++l)
    for (int64_t j = 16; j < v; ++j) m[(i0 + l) * v + j] = tr[j * 16 + l];
}

template <typename T>
__attribute__((always_inline)) inline void softmax_rows(T* m, int64_t v, T* tr) {
  typedef typename Simd16<T>::V V;
  int64_t i0 = 0;
  for (; i0 + 16 <= v; i0 += 16) {
    rows_to_lanes(m, v, i0, tr);
    V* col = reinterpret_cast<V*>(tr);
    V mx = col[0];
    for (int64_t j = 1; j < v; ++j) mx = mx < col[j] ? col[j] : mx;  // std::max(mx, r_j)
    for (int64_t j = 0; j < v; ++j) col[j] -= mx;
    for (int64_t k = 0; k < 16 * v; ++k) tr[k] = exp_nonpositive(tr[k]);
    V sum = {};
    for (int64_t j = 0; j < v; ++j) sum += col[j];
    const V inv = T(1) / sum;
    for (int64_t j = 0; j < v; ++j) col[j] *= inv;
    lanes_to_rows(tr, v, i0, m);
  }
  for (; i0 < v; ++i0) softmax_row(m + i0 * v, v);
}

template <typename T>
__attribute__((always_inline)) inline void softmax_rows_backward(const T* p, T* g, int64_t v, T* tr) {
  typedef typename Simd16<T>::V V;
  int64_t i0 = 0;
  for (; i0 + 16 <= v; i0 += 16) {
    rows_to_lanes(p, v, i0, tr);
    rows_to_lanes(g, v, i0, tr + 16 * v);
    const V* pc = reinterpret_cast<const V*>(tr);
    V* gc = reinterpret_cast<V*>(tr + 16 * v);
    V dotp = {};
    for (int64_t j = 0; j < v; ++j) dotp += pc[j] * gc[j];
    for (int64_t j = 0; j < v; ++j) gc[j] = pc[j] * (gc[j] - dotp);
    lanes_to_rows(tr + 16 * v, v, i0, g);
  }
  for (; i0 < v; ++i0) softmax_row_backward(p + i0 * v, g + i0 * v, v);
}

// The attention term of one graph: sl/sr [V] the scores' halves, att [V, V] = LeakyReLU(e)
// or its row softmax (tr: softmax_rows' scratch). The halves 16 nodes at a time (dots16),
// then 4 (dot4: dot()'s bits), then one by one, the a half's loads shared; the LeakyReLU 16
// nodes j at a time (GCC vectors: GCC left this loop scalar, with a branch on the score's
// sign).
template <typename T>
__attribute__((always_inline)) inline void attention_term(const GraphTerms<T>& t, const T* zn, T* sl, T* sr, T* att,
                                                          T* tr, int64_t v, int64_t c) {
  typedef typename Simd16<T>::V V;
  int64_t i = 0;
  for (; i + 16 <= v; i += 16) {
    dots16(t.al, zn + i * c, c, c, sl + i);
    dots16(t.ar, zn + i * c, c, c, sr + i);
  }
  for (; i + 4 <= v; i += 4) {
    const T* zs[4] = {zn + i * c, zn + (i + 1) * c, zn + (i + 2) * c, zn + (i + 3) * c};
    dot4(t.al, zs, c, sl + i);
    dot4(t.ar, zs, c, sr + i);
  }
  for (; i < v; ++i) {
    sl[i] = dot(t.al, zn + i * c, c);
    sr[i] = dot(t.ar, zn + i * c, c);
  }
  for (i = 0; i < v; ++i) {
    T* ai = att + i * v;
    const T si = sl[i];
    int64_t j = 0;
    for (; j + 16 <= v; j += 16) {
      const V e = si + *reinterpret_cast<const V*>(sr + j);
      *reinterpret_cast<V*>(ai + j) = e > V{} ? e : t.slope * e;
    }
    for (; j < v; ++j) {
      const T e = si + sr[j];
      ai[j] = e > T(0) ? e : t.slope * e;
    }
  }
  if (t.att_softmax) softmax_rows(att, v, tr);
}

// M [V, V] of one graph (sl, sr, att, tr: scratch).
template <typename T>
__attribute__((always_inline)) inline void graph_mixing_matrix(const GraphTerms<T>& t, const T* zn, T* mn, T* sl,
                                                               T* sr, T* att, T* tr, int64_t v, int64_t c) {
  if (t.al) attention_term(t, zn, sl, sr, att, tr, v, c);
  for (int64_t k = 0; k < v * v; ++k) {
    T l = t.al ? att[k] : T(0);  // the order of graph_conv_mixing's additions
    if (t.intr) l = t.intr_scales ? l * t.intr[k] : l + t.intr[k];
    if (t.adj) l += t.adj[k];
    mn[k] = l;
  }
  softmax_rows(mn, v, tr);
}

template <typename T>
__attribute__((always_inline)) inline void graph_conv_forward(const GraphTerms<T>& t, const T* z, const T* s,
                                                              const T* g, T* m, T* out, T* scratch, int64_t n0,
                                                              int64_t n1, int64_t v, int64_t c) {
  T *sl = scratch, *sr = sl + v, *att = sr + v, *y = att + v * v, *tr = y + v * c;
  for (int64_t n = n0; n < n1; ++n) {
    const T* zn = z + n * v * c;
    T* mn = m + n * v * v;
    if (t.att_keep) {
      att = t.att_keep + n * attention_kept_size(v);
      sl = att + v * v;
      sr = sl + v;
    }
    graph_mixing_matrix(t, zn, mn, sl, sr, att, tr, v, c);
    scaled_forward_graph<T>(mn, zn, s, g, nullptr, nullptr, 0, out + n * v * c, y, v, c);
  }
}

// Backward for graphs n0..n1; the parameter gradients are summed into this chunk's
// accumulators: gs [V, C], gg [C], gi [V, V] (IntrinA), ga [2C].
template <typename T>
__attribute__((always_inline)) inline void graph_conv_backward(const GraphTerms<T>& t, const T* z, const T* s,
                                                               const T* g, const T* m, const T* grad, T* gz,
                                                               T* gs, T* gg, T* gi, T* ga, T* scratch, int64_t n0,
                                                               int64_t n1, int64_t v, int64_t c) {
  T *sl = scratch, *gm = sl + v, *gsr = gm + v * v, *y = gsr + v, *h = y + v * c, *tr = h + v * c;
  for (int64_t n = n0; n < n1; ++n) {
    const T* zn = z + n * v * c;
    const T* mn = m + n * v * v;
    T* gzn = gz + n * v * c;
    scaled_backward_graph<T>(mn, zn, s, g, grad + n * v * c, gzn, gm, gs, gg, y, h, v, c);
    // Through M = softmax(logits), in place in gm: dM -> d logits.
    softmax_rows_backward(mn, gm, v, tr);
    if (t.intr && !t.intr_scales)
      for (int64_t k = 0; k < v * v; ++k) gi[k] += gm[k];
    if (!t.al) continue;
    // The forward's Atten and score halves; sl takes the left halves' gradients.
    const T* att_n = t.att_kept + n * attention_kept_size(v);
    const T *sl_n = att_n + v * v, *sr_n = sl_n + v;
    if (t.intr && t.intr_scales)  // logits = Atten * IntrinA: into d IntrinA and d Atten
      for (int64_t k = 0; k < v * v; ++k) {
        gi[k] += gm[k] * att_n[k];
        gm[k] *= t.intr[k];
      }
    if (t.att_softmax) softmax_rows_backward(att_n, gm, v, tr);  // d logits = d Atten -> d e
    for (int64_t j = 0; j < v; ++j) gsr[j] = T(0);
    typedef typename Simd16<T>::V V;
    for (int64_t i = 0; i < v; ++i) {
      T* gr = gm + i * v;  // d e, then through the LeakyReLU in place
      const T si = sl_n[i];
      int64_t j = 0;
      for (; j + 16 <= v; j += 16) {  // 16 nodes j at a time, as the forward
        const V e = si + *reinterpret_cast<const V*>(sr_n + j);
        const V gv = *reinterpret_cast<const V*>(gr + j);
        const V ge = e > V{} ? gv : gv * t.slope;
        *reinterpret_cast<V*>(gr + j) = ge;
        *reinterpret_cast<V*>(gsr + j) = *reinterpret_cast<const V*>(gsr + j) + ge;
      }
      for (; j < v; ++j) {
        const T e = si + sr_n[j];
        const T ge = e > T(0) ? gr[j] : gr[j] * t.slope;
        gr[j] = ge;
        gsr[j] += ge;
      }
      T gsl = T(0);
      for (j = 0; j < v; ++j) gsl += gr[j];
      sl[i] = gsl;
    }
    // grad z_i += gsl_i a_l + gsr_i a_r; grad a_l += gsl_i z_i, grad a_r += gsr_i z_i.
    // One loop per output: GCC left the single loop over all three scalar ("complicated
    // access pattern"), a quarter of this backward's time at 512 channels.
    const T *al = t.al, *ar = t.ar;
    T *gal = ga, *gar = ga + c;
    for (int64_t i = 0; i < v; ++i) {
      const T* zi = zn + i * c;
      T* gzi = gzn + i * c;
      const T gl = sl[i], gr = gsr[i];
      for (int64_t k = 0; k < c; ++k) gzi[k] += gl * al[k] + gr * ar[k];
      for (int64_t k = 0; k < c; ++k) gal[k] += gl * zi[k];
      for (int64_t k = 0; k < c; ++k) gar[k] += gr * zi[k];
    }
  }
}

// Scratch per task: forward 2V + V^2 + VC, backward 2V + V^2 + 2VC, and 32 V for the
// transposed rows of softmax_rows(_backward).
int64_t graph_scratch(int64_t v, int64_t c) { return 2 * v + v * v + 2 * v * c + 32 * v; }

LIFTKIT_SIMD_CLONES void graph_conv_forward_f(const GraphTerms<float>& t, const float* z, const float* s,
                                              const float* g, float* m, float* out, float* scratch, int64_t n0,
                                              int64_t n1, int64_t v, int64_t c) {
  graph_conv_forward<float>(t, z, s, g, m, out, scratch, n0, n1, v, c);
}
LIFTKIT_SIMD_CLONES void graph_conv_backward_f(const GraphTerms<float>& t, const float* z, const float* s,
                                               const float* g, const float* m, const float* grad, float* gz,
                                               float* gs, float* gg, float* gi, float* ga, float* scratch,
                                               int64_t n0, int64_t n1, int64_t v, int64_t c) {
  graph_conv_backward<float>(t, z, s, g, m, grad, gz, gs, gg, gi, ga, scratch, n0, n1, v, c);
}
void graph_conv_forward_any(const GraphTerms<float>& t, const float* z, const float* s, const float* g, float* m,
                            float* out, float* scratch, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  graph_conv_forward_f(t, z, s, g, m, out, scratch, n0, n1, v, c);
}
void graph_conv_forward_any(const GraphTerms<double>& t, const double* z, const double* s, const double* g,
                            double* m, double* out, double* scratch, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  graph_conv_forward<double>(t, z, s, g, m, out, scratch, n0, n1, v, c);
}
void graph_conv_backward_any(const GraphTerms<float>& t, const float* z, const float* s, const float* g,
                             const float* m, const float* grad, float* gz, float* gs, float* gg, float* gi,
                             float* ga, float* scratch, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  graph_conv_backward_f(t, z, s, g, m, grad, gz, gs, gg, gi, ga, scratch, n0, n1, v, c);
}
void graph_conv_backward_any(const GraphTerms<double>& t, const double* z, const double* s, const double* g,
                             const double* m, const double* grad, double* gz, double* gs, double* gg, double* gi,
                             double* ga, double* scratch, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  graph_conv_backward<double>(t, z, s, g, m, grad, gz, gs, gg, gi, ga, scratch, n0, n1, v, c);
}

template <typename T>
const T* optional_ptr(const torch::Tensor& t) {
  return t.numel() > 0 ? t.data_ptr<T>() : nullptr;
}

template <typename T>
GraphTerms<T> graph_terms(const torch::Tensor& intrinsic, const torch::Tensor& a, const torch::Tensor& adjacency,
                          double slope, bool att_softmax, bool intr_scales, int64_t c) {
  GraphTerms<T> t;
  if (a.numel() > 0) {
    t.al = a.data_ptr<T>();
    t.ar = t.al + c;
  }
  t.intr = optional_ptr<T>(intrinsic);
  t.adj = optional_ptr<T>(adjacency);
  t.slope = static_cast<T>(slope);
  t.att_softmax = att_softmax;
  t.intr_scales = intr_scales;
  return t;
}

struct GraphConvFn : public torch::autograd::Function<GraphConvFn> {
  // Absent terms are empty [0] tensors (autograd's inputs may not be undefined).
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& z, const torch::Tensor& intrinsic,
                               const torch::Tensor& a, const torch::Tensor& adjacency, const torch::Tensor& s,
                               const torch::Tensor& g, double slope, bool att_softmax, bool intr_scales,
                               bool keep_attention) {
    const int64_t n = z.size(0), v = z.size(1), c = z.size(2);
    torch::Tensor out = torch::empty_like(z), m = torch::empty({n, v, v}, z.options());
    // With attention and a backward to come, its term per graph is kept for the backward
    // (V^2 + 2V numbers a graph against the V C of z), which would compute it again.
    torch::Tensor kept = keep_attention && a.numel() > 0 ? torch::empty({n, attention_kept_size(v)}, z.options())
                                                          : torch::empty({0}, z.options());
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "graph_conv_fused", [&] {
      GraphTerms<scalar_t> t = graph_terms<scalar_t>(intrinsic, a, adjacency, slope, att_softmax, intr_scales, c);
      if (kept.numel() > 0) t.att_keep = kept.data_ptr<scalar_t>();
      const scalar_t* zp = z.data_ptr<scalar_t>();
      const scalar_t *sp = optional_ptr<scalar_t>(s), *gp = optional_ptr<scalar_t>(g);
      scalar_t *mp = m.data_ptr<scalar_t>(), *op = out.data_ptr<scalar_t>();
      at::parallel_for(0, n, grain(v, c), [&](int64_t n0, int64_t n1) {
        std::vector<scalar_t> scratch(static_cast<size_t>(graph_scratch(v, c)));
        graph_conv_forward_any(t, zp, sp, gp, mp, op, scratch.data(), n0, n1, v, c);
      });
    });
    ctx->save_for_backward({z, intrinsic, a, adjacency, s, g, m, kept});
    ctx->saved_data["slope"] = slope;
    ctx->saved_data["att_softmax"] = att_softmax;
    ctx->saved_data["intr_scales"] = intr_scales;
    return out;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &z = saved[0], &intrinsic = saved[1], &a = saved[2], &adjacency = saved[3];
    const torch::Tensor &s = saved[4], &g = saved[5], &m = saved[6], &kept = saved[7];
    const double slope = ctx->saved_data["slope"].toDouble();
    const bool att_softmax = ctx->saved_data["att_softmax"].toBool();
    const bool intr_scales = ctx->saved_data["intr_scales"].toBool();
    const torch::Tensor grad = grads[0].contiguous();
    const int64_t n = z.size(0), v = z.size(1), c = z.size(2);
    const int64_t chunks = reduction_chunks(n);
    const auto opts = z.options();
    torch::Tensor gz = torch::empty_like(z);
    // One accumulator per chunk and parameter, added in chunk order (thread-count independent).
    torch::Tensor gs = torch::zeros({s.numel() > 0 ? chunks : 0, v, c}, opts);
    torch::Tensor gg = torch::zeros({g.numel() > 0 ? chunks : 0, c}, opts);
    torch::Tensor gi = torch::zeros({intrinsic.numel() > 0 ? chunks : 0, v, v}, opts);
    torch::Tensor ga = torch::zeros({a.numel() > 0 ? chunks : 0, 2 * c}, opts);
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "graph_conv_fused_backward", [&] {
      GraphTerms<scalar_t> t = graph_terms<scalar_t>(intrinsic, a, adjacency, slope, att_softmax, intr_scales, c);
      LIFTKIT_ASSERT(a.numel() == 0 || kept.numel() > 0, "graph conv backward without the forward's attention term");
      if (kept.numel() > 0) t.att_kept = kept.data_ptr<scalar_t>();
      const scalar_t *zp = z.data_ptr<scalar_t>(), *mp = m.data_ptr<scalar_t>(), *dp = grad.data_ptr<scalar_t>();
      const scalar_t *sp = optional_ptr<scalar_t>(s), *gp = optional_ptr<scalar_t>(g);
      scalar_t* gzp = gz.data_ptr<scalar_t>();
      auto acc = [](torch::Tensor& t, int64_t k, int64_t size) {
        return t.numel() > 0 ? t.data_ptr<scalar_t>() + k * size : nullptr;
      };
      for_each_reduction_chunk<scalar_t>(n, graph_scratch(v, c), [&](int64_t k, int64_t n0, int64_t n1,
                                                                     scalar_t* scratch) {
        graph_conv_backward_any(t, zp, sp, gp, mp, dp, gzp, acc(gs, k, v * c), acc(gg, k, c), acc(gi, k, v * v),
                                acc(ga, k, 2 * c), scratch, n0, n1, v, c);
      });
    });
    auto total = [](const torch::Tensor& t) { return t.numel() > 0 ? t.sum(0) : torch::Tensor(); };
    std::vector<torch::Tensor> out = {gz, total(gi), total(ga), torch::Tensor(), total(gs), total(gg)};
    out.resize(10);  // none for slope, att_softmax, intr_scales, keep_attention
    return out;
  }
};

// ---- A frame-field attention layer in training: BN, attention, ReLU, dropout --------
// One node for bn -> frame_field_attention_fused -> relu_dropout (graph_attention.cpp), so
// that the BN's output and the attention's are never written out: per graph, its rows
// normalised into scratch (xn = x a + b with the batch's a, b), the attention of
// frame_field_attention_fused on xn, then ReLU and the dropout mask of relu_dropout_seeded
// (flat index into y) on the graph's output while it is in cache. The backward recomputes
// xn the same way, takes the gradient through the mask (from y, as relu_dropout's), the
// attention and into the BN's two sums in one pass per graph, and writes dx in a second
// pass over the rows. Scratch per task: xn and (backward) the ReLU's gradient, [V, C] each,
// then graph_scratch's.
template <typename T>
__attribute__((always_inline)) inline void normalise_graph(const T* x, const T* a, const T* b, T* xn, int64_t v,
                                                           int64_t c) {
  for (int64_t i = 0; i < v; ++i)
    for (int64_t k = 0; k < c; ++k) xn[i * c + k] = x[i * c + k] * a[k] + b[k];
}

template <typename T>
__attribute__((always_inline)) inline void attention_layer_forward(const GraphTerms<T>& t, const T* x, const T* a,
                                                                   const T* b, T* m, T* y, T* scratch, uint64_t seed,
                                                                   uint32_t thr, T scale, bool mask, int64_t n0,
                                                                   int64_t n1, int64_t v, int64_t c) {
  T *xn = scratch, *rest = scratch + v * c;
  for (int64_t n = n0; n < n1; ++n) {
    normalise_graph(x + n * v * c, a, b, xn, v, c);
    GraphTerms<T> tn = t;  // graph n as graph_conv_forward's graph 0
    if (t.att_keep) tn.att_keep = t.att_keep + n * attention_kept_size(v);
    T* yn = y + n * v * c;
    graph_conv_forward<T>(tn, xn, nullptr, nullptr, m + n * v * v, yn, rest, 0, 1, v, c);
    const auto base = static_cast<uint64_t>(n * v * c);
    for (int64_t k = 0; k < v * c; ++k) {
      const T relu = relu_of(yn[k]);
      yn[k] = mask ? relu * keep_factor(seed, base + static_cast<uint64_t>(k), thr, scale) : relu;
    }
  }
}

// Graphs n0..n1: gz = dL/d xn into gz (x's layout), gi / ga this chunk's IntrinA and a
// accumulators, acc [2C] its BN sums (sum gz, sum gz xhat) in double, rows in order.
template <typename T>
__attribute__((always_inline)) inline void attention_layer_backward(
    const GraphTerms<T>& t, const T* x, const T* a, const T* b, const T* mean, const T* invstd, const T* y,
    const T* grad, T scale, const T* m, T* gz, T* gi, T* ga, double* acc, T* scratch, int64_t n0, int64_t n1, int64_t v,
    int64_t c) {
  T *xn = scratch, *gy = xn + v * c, *rest = gy + v * c;
  for (int64_t n = n0; n < n1; ++n) {
    const T* xg = x + n * v * c;
    normalise_graph(xg, a, b, xn, v, c);
    const T *yn = y + n * v * c, *gn = grad + n * v * c;
    for (int64_t k = 0; k < v * c; ++k) gy[k] = gn[k] * (yn[k] > T(0) ? scale : T(0));
    GraphTerms<T> tn = t;
    tn.att_kept = t.att_kept + n * attention_kept_size(v);
    T* gzn = gz + n * v * c;
    graph_conv_backward<T>(tn, xn, nullptr, nullptr, m + n * v * v, gy, gzn, nullptr, nullptr, gi, ga, rest, 0, 1, v,
                           c);
    for (int64_t i = 0; i < v; ++i)
      for (int64_t j = 0; j < c; ++j) {
        const T g = gzn[i * c + j];
        acc[j] += static_cast<double>(g);
        acc[c + j] += static_cast<double>(g * (xg[i * c + j] - mean[j]) * invstd[j]);
      }
  }
}

// The BN's input gradient in place: g = k (g - dbeta / N - xhat dgamma / N) over rows r0..r1
// (fused_bn.cpp's formula).
template <typename T>
__attribute__((always_inline)) inline void bn_input_gradient(const T* x, T* g, int64_t r0, int64_t r1, int64_t c,
                                                             const T* mean, const T* invstd, const T* k,
                                                             const T* dbeta_n, const T* dgamma_n) {
  for (int64_t r = r0; r < r1; ++r)
    for (int64_t j = 0; j < c; ++j) {
      const T xhat = (x[r * c + j] - mean[j]) * invstd[j];
      g[r * c + j] = k[j] * (g[r * c + j] - dbeta_n[j] - xhat * dgamma_n[j]);
    }
}

LIFTKIT_SIMD_CLONES void attention_layer_forward_f(const GraphTerms<float>& t, const float* x, const float* a,
                                                   const float* b, float* m, float* y, float* scratch, uint64_t seed,
                                                   uint32_t thr, float scale, bool mask, int64_t n0, int64_t n1,
                                                   int64_t v, int64_t c) {
  attention_layer_forward<float>(t, x, a, b, m, y, scratch, seed, thr, scale, mask, n0, n1, v, c);
}
LIFTKIT_SIMD_CLONES void attention_layer_backward_f(const GraphTerms<float>& t, const float* x, const float* a,
                                                    const float* b, const float* mean, const float* invstd,
                                                    const float* y, const float* grad, float scale, const float* m,
                                                    float* gz, float* gi, float* ga, double* acc, float* scratch,
                                                    int64_t n0, int64_t n1, int64_t v, int64_t c) {
  attention_layer_backward<float>(t, x, a, b, mean, invstd, y, grad, scale, m, gz, gi, ga, acc, scratch, n0, n1, v, c);
}
LIFTKIT_SIMD_CLONES void bn_input_gradient_f(const float* x, float* g, int64_t r0, int64_t r1, int64_t c,
                                             const float* mean, const float* invstd, const float* k,
                                             const float* dbeta_n, const float* dgamma_n) {
  bn_input_gradient<float>(x, g, r0, r1, c, mean, invstd, k, dbeta_n, dgamma_n);
}
LIFTKIT_CLONE_DISPATCH(attention_layer_forward)  // float clones only: bf16 rows take the composition
LIFTKIT_CLONE_DISPATCH(attention_layer_backward)
LIFTKIT_CLONE_DISPATCH(bn_input_gradient)

struct FrameAttentionLayerFn : public torch::autograd::Function<FrameAttentionLayerFn> {
  // x: rows [N V, C] of N graphs of V frames; intrinsic empty [0] when off.
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               const torch::Tensor& bias, const torch::Tensor& intrinsic, const torch::Tensor& a,
                               torch::Tensor running_mean, torch::Tensor running_var, double momentum, double eps,
                               double slope, double p, int64_t seed, int64_t v) {
    RECORD_FUNCTION("liftkit::frame_attention_layer", std::vector<c10::IValue>());
    const int64_t rows = x.size(0), c = x.size(1), n = rows / v;
    const BatchNormBatch bn = batch_norm_batch(x, weight, bias, running_mean, running_var, momentum, eps);
    torch::Tensor y = torch::empty_like(x), m = torch::empty({n, v, v}, x.options());
    torch::Tensor kept = torch::empty({n, attention_kept_size(v)}, x.options());
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "frame_attention_layer", [&] {
      GraphTerms<scalar_t> t = graph_terms<scalar_t>(intrinsic, a, torch::Tensor(), slope,
                                                     /*att_softmax=*/intrinsic.numel() > 0, /*intr_scales=*/true, c);
      t.att_keep = kept.data_ptr<scalar_t>();
      const scalar_t *xp = x.data_ptr<scalar_t>(), *ap = bn.a.data_ptr<scalar_t>(), *bp = bn.b.data_ptr<scalar_t>();
      scalar_t *mp = m.data_ptr<scalar_t>(), *yp = y.data_ptr<scalar_t>();
      const uint32_t thr = drop_threshold(p);
      const auto scale = static_cast<scalar_t>(1.0 / (1.0 - p));
      at::parallel_for(0, n, grain(v, c), [&](int64_t n0, int64_t n1) {
        std::vector<scalar_t> scratch(static_cast<size_t>(v * c + graph_scratch(v, c)));
        run_attention_layer_forward<scalar_t>(t, xp, ap, bp, mp, yp, scratch.data(), static_cast<uint64_t>(seed), thr,
                                              scale, p > 0.0, n0, n1, v, c);
      });
    });
    ctx->save_for_backward({x, y, weight, intrinsic, a, bn.mean, bn.invstd, bn.a, bn.b, m, kept});
    ctx->saved_data["slope"] = slope;
    ctx->saved_data["p"] = p;
    ctx->saved_data["rows"] = bn.rows;
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    RECORD_FUNCTION("liftkit::frame_attention_layer_backward", std::vector<c10::IValue>());
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &y = saved[1], &weight = saved[2], &intrinsic = saved[3], &a = saved[4];
    const torch::Tensor &mean = saved[5], &invstd = saved[6], &bn_a = saved[7], &bn_b = saved[8];
    const torch::Tensor &m = saved[9], &kept = saved[10];
    const double slope = ctx->saved_data["slope"].toDouble(), p = ctx->saved_data["p"].toDouble();
    const int64_t count = ctx->saved_data["rows"].toInt();
    const torch::Tensor grad = grads[0].to(x.scalar_type()).contiguous();
    const int64_t rows = x.size(0), c = x.size(1), v = m.size(1), n = m.size(0);
    const int64_t chunks = reduction_chunks(n);
    const auto opts = x.options();
    torch::Tensor gx = torch::empty_like(x);  // dL/d xn, then dL/dx in place
    torch::Tensor gi = torch::zeros({intrinsic.numel() > 0 ? chunks : 0, v, v}, opts);
    torch::Tensor ga = torch::zeros({chunks, 2 * c}, opts);
    std::vector<double> acc(static_cast<size_t>(chunks * 2 * c), 0.0);
    torch::Tensor dgamma, dbeta;
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "frame_attention_layer_backward", [&] {
      GraphTerms<scalar_t> t = graph_terms<scalar_t>(intrinsic, a, torch::Tensor(), slope,
                                                     /*att_softmax=*/intrinsic.numel() > 0, /*intr_scales=*/true, c);
      t.att_kept = kept.data_ptr<scalar_t>();
      const scalar_t *xp = x.data_ptr<scalar_t>(), *yp = y.data_ptr<scalar_t>(), *dp = grad.data_ptr<scalar_t>();
      const scalar_t *ap = bn_a.data_ptr<scalar_t>(), *bp = bn_b.data_ptr<scalar_t>(), *mp = m.data_ptr<scalar_t>();
      const scalar_t *meanp = mean.data_ptr<scalar_t>(), *invp = invstd.data_ptr<scalar_t>();
      scalar_t* gxp = gx.data_ptr<scalar_t>();
      const auto scale = static_cast<scalar_t>(1.0 / (1.0 - p));
      for_each_reduction_chunk<scalar_t>(n, 2 * v * c + graph_scratch(v, c), [&](int64_t k, int64_t n0, int64_t n1,
                                                                                 scalar_t* scratch) {
        scalar_t* gik = gi.numel() > 0 ? gi.data_ptr<scalar_t>() + k * v * v : nullptr;
        run_attention_layer_backward<scalar_t>(t, xp, ap, bp, meanp, invp, yp, dp, scale, mp, gxp, gik,
                                               ga.data_ptr<scalar_t>() + k * 2 * c, &acc[k * 2 * c], scratch, n0, n1,
                                               v, c);
      });
      std::vector<double> sums(static_cast<size_t>(2 * c), 0.0);  // chunk order
      for (int64_t k = 0; k < chunks; ++k)
        for (int64_t j = 0; j < 2 * c; ++j) sums[j] += acc[k * 2 * c + j];
      const torch::Tensor w = weight.contiguous();
      const scalar_t* wp = w.data_ptr<scalar_t>();
      const auto cs = static_cast<size_t>(c);
      std::vector<scalar_t> kv(cs), dbeta_n(cs), dgamma_n(cs);
      for (int64_t j = 0; j < c; ++j) {
        kv[j] = wp[j] * invp[j];
        dbeta_n[j] = static_cast<scalar_t>(sums[j] / static_cast<double>(count));
        dgamma_n[j] = static_cast<scalar_t>(sums[c + j] / static_cast<double>(count));
      }
      at::parallel_for(0, rows, std::max<int64_t>(1, kGrain / c), [&](int64_t r0, int64_t r1) {
        run_bn_input_gradient<scalar_t>(xp, gxp, r0, r1, c, meanp, invp, kv.data(), dbeta_n.data(), dgamma_n.data());
      });
      const auto to_param = [&](int64_t offset) {
        return torch::from_blob(sums.data() + offset, {c}, torch::kDouble)
            .to(weight.scalar_type(), /*non_blocking=*/false, /*copy=*/true);  // never a view of sums
      };
      dbeta = to_param(0);
      dgamma = to_param(c);
    });
    auto total = [](const torch::Tensor& t) { return t.numel() > 0 ? t.sum(0) : torch::Tensor(); };
    std::vector<torch::Tensor> out = {gx, dgamma, dbeta, total(gi), total(ga)};
    out.resize(13);  // none for the running statistics and the scalars
    return out;
  }
};

// x [N, V, C] and the optional per-node scale [V, C] and self weight [C].
void check_nodes_and_terms(const char* what, const torch::Tensor& x, const torch::Tensor& node_scale,
                           const torch::Tensor& self_weight) {
  TORCH_CHECK(x.dim() == 3, what, ": x must be [N, V, C], got ", x.sizes());
  const int64_t v = x.size(1), c = x.size(2);
  TORCH_CHECK(!node_scale.defined() || (node_scale.dim() == 2 && node_scale.size(0) == v && node_scale.size(1) == c),
              what, ": node_scale must be [", v, ", ", c, "], got ", node_scale.sizes());
  TORCH_CHECK(!self_weight.defined() || (self_weight.dim() == 1 && self_weight.size(0) == c), what,
              ": self_weight must be [", c, "], got ", self_weight.sizes());
}

void check_mix_args(const char* what, const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& node_scale,
                    const torch::Tensor& self_weight) {
  check_nodes_and_terms(what, x, node_scale, self_weight);
  const int64_t n = x.size(0), v = x.size(1);
  TORCH_CHECK((m.dim() == 2 && m.size(0) == v && m.size(1) == v) ||
                  (m.dim() == 3 && m.size(0) == n && m.size(1) == v && m.size(2) == v),
              what, ": m must be [", v, ", ", v, "] or [", n, ", ", v, ", ", v, "], got ", m.sizes());
}

// The kernel takes every operand on the CPU, and all double (tests) or all float32 / bf16.
// bf16 (train.precision = bf16) takes the float kernel after a cast of the bf16 operand(s),
// against ATen's per-graph bf16 matmuls (where autocast would send matmul). The result
// stays float32: the BatchNorm that follows in both attention families normalises
// features that the (near-uniform) mixing has made alike across nodes, and bf16 rounding
// of its input would be most of what it sees of their differences.
// Returns the kernel's type for these operands, or nullopt (other devices and type mixes).
std::optional<torch::ScalarType> kernel_type(const std::vector<torch::Tensor>& operands) {
  auto all = [&](auto pred) {
    return std::all_of(operands.begin(), operands.end(), [&](const torch::Tensor& t) { return !t.defined() || pred(t); });
  };
  const bool cpu = all([](const torch::Tensor& t) { return t.device().is_cpu(); });
  const bool dbl = all([](const torch::Tensor& t) { return t.scalar_type() == torch::kDouble; });
  const bool flt = all([](const torch::Tensor& t) {
    return t.scalar_type() == torch::kFloat || t.scalar_type() == torch::kBFloat16;
  });
  if (!cpu || !(dbl || flt)) return std::nullopt;
  return dbl ? torch::kDouble : torch::kFloat;
}

// Whether autograd will record an op on these operands (so that its backward may run).
bool backward_to_come(const std::vector<torch::Tensor>& operands) {
  return torch::GradMode::is_enabled() && std::any_of(operands.begin(), operands.end(), [](const torch::Tensor& t) {
           return t.defined() && t.requires_grad();
         });
}

// t contiguous in the kernel's type, or an empty [0] tensor when t is undefined.
torch::Tensor kernel_operand(const torch::Tensor& t, const torch::Tensor& x, torch::ScalarType type) {
  return t.defined() ? t.to(type).contiguous() : torch::empty({0}, x.options().dtype(type));
}

// mix_nodes_scaled on checked arguments: the kernel, or the same arithmetic in ATen ops.
torch::Tensor mix_checked(const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& node_scale,
                          const torch::Tensor& self_weight) {
  if (const auto type = kernel_type({m, x, node_scale, self_weight})) {
    auto as = [&](const torch::Tensor& t) { return kernel_operand(t, x, *type); };
    return MixNodesScaledFn::apply(as(m), as(x), as(node_scale), as(self_weight));
  }
  // CUDA and other type mixes: the same arithmetic in ATen ops (batched matmul).
  torch::Tensor out = torch::matmul(m, node_scale.defined() ? x * node_scale : x);
  return self_weight.defined() ? out + x * self_weight : out;
}
}  // namespace

torch::Tensor mix_nodes(const torch::Tensor& m, const torch::Tensor& x) {
  check_mix_args("mix_nodes", m, x, {}, {});
  return mix_checked(m, x, {}, {});  // the same kernel, no scale and no self term
}

torch::Tensor mix_nodes_scaled(const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& node_scale,
                               const torch::Tensor& self_weight) {
  check_mix_args("mix_nodes_scaled", m, x, node_scale, self_weight);
  return mix_checked(m, x, node_scale, self_weight);
}

torch::Tensor mix_nodes_scaled_affine_relu(const torch::Tensor& m, const torch::Tensor& x,
                                           const torch::Tensor& node_scale, const torch::Tensor& self_weight,
                                           const torch::Tensor& scale, const torch::Tensor& shift) {
  check_mix_args("mix_nodes_scaled_affine_relu", m, x, node_scale, self_weight);
  const int64_t v = x.size(1), c = x.size(2);
  TORCH_CHECK(scale.defined() && shift.defined() && scale.sizes() == shift.sizes() &&
                  ((scale.dim() == 2 && scale.size(0) == v && scale.size(1) == c) ||
                   (scale.dim() == 1 && scale.size(0) == c)),
              "mix_nodes_scaled_affine_relu: scale and shift must both be [", v, ", ", c, "] or [", c, "], got ",
              scale.sizes(), " and ", shift.sizes());
  const std::vector<torch::Tensor> operands = {m, x, node_scale, self_weight, scale, shift};
  TORCH_CHECK(!backward_to_come(operands), "mix_nodes_scaled_affine_relu: inference only (an operand requires grad)");
  if (const auto type = kernel_type(operands)) {
    auto as = [&](const torch::Tensor& t) { return kernel_operand(t, x, *type); };
    return run_scaled_forward(as(m), as(x), as(node_scale), as(self_weight), as(scale), as(shift));
  }
  return torch::relu(mix_checked(m, x, node_scale, self_weight) * scale + shift);
}

torch::Tensor graph_conv_fused(const torch::Tensor& z, const torch::Tensor& intrinsic, const torch::Tensor& a,
                               const torch::Tensor& adjacency, double negative_slope, bool attention_softmax,
                               const torch::Tensor& node_scale, const torch::Tensor& self_weight) {
  check_nodes_and_terms("graph_conv_fused", z, node_scale, self_weight);
  const int64_t v = z.size(1), c = z.size(2);
  for (const torch::Tensor* t : {&intrinsic, &adjacency})
    TORCH_CHECK(!t->defined() || (t->dim() == 2 && t->size(0) == v && t->size(1) == v),
                "graph_conv_fused: IntrinA and A must be [", v, ", ", v, "], got ", t->sizes());
  TORCH_CHECK(!a.defined() || (a.dim() == 1 && a.size(0) == 2 * c), "graph_conv_fused: a must be [", 2 * c,
              "], got ", a.sizes());
  const auto type = kernel_type({z, intrinsic, a, adjacency, node_scale, self_weight});
  if (!type) return {};
  auto as = [&](const torch::Tensor& t) { return kernel_operand(t, z, *type); };
  return GraphConvFn::apply(as(z), as(intrinsic), as(a), as(adjacency), as(node_scale), as(self_weight),
                            negative_slope, attention_softmax, /*intr_scales=*/false,
                            backward_to_come({z, intrinsic, a, node_scale, self_weight}));
}

torch::Tensor frame_field_attention_fused(const torch::Tensor& x, const torch::Tensor& intrinsic,
                                          const torch::Tensor& a, double negative_slope) {
  check_nodes_and_terms("frame_field_attention_fused", x, {}, {});
  const int64_t v = x.size(1), c = x.size(2);
  TORCH_CHECK(!intrinsic.defined() || (intrinsic.dim() == 2 && intrinsic.size(0) == v && intrinsic.size(1) == v),
              "frame_field_attention_fused: IntrinA must be [", v, ", ", v, "], got ", intrinsic.sizes());
  TORCH_CHECK(a.defined() && a.dim() == 1 && a.size(0) == 2 * c, "frame_field_attention_fused: a must be [", 2 * c,
              "], got ", a.sizes());
  const auto type = kernel_type({x, intrinsic, a});
  if (!type) return {};
  auto as = [&](const torch::Tensor& t) { return kernel_operand(t, x, *type); };
  const torch::Tensor none = torch::empty({0}, x.options().dtype(*type));
  // Attention only: M = softmax_j(e) (the logits are e itself); with IntrinA: M =
  // softmax_j(softmax_j(e) * IntrinA).
  return GraphConvFn::apply(as(x), as(intrinsic), as(a), none, none, none, negative_slope,
                            /*att_softmax=*/intrinsic.defined(), /*intr_scales=*/true,
                            backward_to_come({x, intrinsic, a}));
}

namespace {
// frame_attention_bn_relu_dropout's arguments checked; whether its node applies to them.
bool attention_layer_applies(const torch::Tensor& rows, const torch::nn::BatchNorm1d& bn,
                             const torch::Tensor& intrinsic, const torch::Tensor& a, int64_t frames, double p) {
  check_p(p);
  TORCH_CHECK(rows.dim() == 2 && rows.size(1) == bn->options.num_features() && frames >= 1 &&
                  rows.size(0) % frames == 0,
              "frame_attention_bn_relu_dropout: rows must be [N * ", frames, ", ", bn->options.num_features(),
              "], got ", rows.sizes());
  const int64_t c = rows.size(1);
  TORCH_CHECK(
      !intrinsic.defined() || (intrinsic.dim() == 2 && intrinsic.size(0) == frames && intrinsic.size(1) == frames),
      "frame_attention_bn_relu_dropout: IntrinA must be [", frames, ", ", frames, "], got ", intrinsic.sizes());
  TORCH_CHECK(a.defined() && a.dim() == 1 && a.size(0) == 2 * c, "frame_attention_bn_relu_dropout: a must be [",
              2 * c, "], got ", a.sizes());
  // Float or double rows of the BN's type (a bf16 run's rows take the composition), no sync_bn.
  const auto type = kernel_type({rows, intrinsic, a});
  return type && rows.scalar_type() == *type && fused_bn_applies(rows, bn) && !batch_norm_sync() && rows.size(0) > 1;
}
}  // namespace

namespace {
// The node on arguments attention_layer_applies has accepted.
torch::Tensor run_attention_layer(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                  const torch::Tensor& intrinsic, const torch::Tensor& a, double negative_slope,
                                  int64_t frames, double p, uint64_t seed) {
  auto as = [&](const torch::Tensor& t) { return kernel_operand(t, rows, rows.scalar_type()); };
  const double momentum = count_batch_norm_batch(bn);
  return FrameAttentionLayerFn::apply(rows.contiguous(), bn->weight, bn->bias, as(intrinsic), as(a), bn->running_mean,
                                      bn->running_var, momentum, bn->options.eps(), negative_slope, p, seed_bits(seed),
                                      frames);
}
}  // namespace

torch::Tensor frame_attention_bn_relu_dropout_seeded(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                                     const torch::Tensor& intrinsic, const torch::Tensor& a,
                                                     double negative_slope, int64_t frames, double p, uint64_t seed) {
  if (!attention_layer_applies(rows, bn, intrinsic, a, frames, p)) return {};
  return run_attention_layer(rows, bn, intrinsic, a, negative_slope, frames, p, seed);
}

torch::Tensor frame_attention_bn_relu_dropout(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                              const torch::Tensor& intrinsic, const torch::Tensor& a,
                                              double negative_slope, int64_t frames, double p) {
  // The seed is drawn only where the node runs (the composition draws its own).
  if (!attention_layer_applies(rows, bn, intrinsic, a, frames, p)) return {};
  return run_attention_layer(rows, bn, intrinsic, a, negative_slope, frames, p, p > 0.0 ? next_dropout_seed() : 0);
}

}  // namespace liftkit::models
