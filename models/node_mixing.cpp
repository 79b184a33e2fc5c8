// mix_nodes: out[n] = M[n] x[n] for many tiny graphs (V = 3..17 nodes, C = 64..1024
// channels). ATen's bmm makes one BLAS call per graph here: measured ~0.5 s per training
// step of a 64-channel gcn_attention (6,912 graphs x 8 layers), against a few ms for these
// loops, which are axpys and dots over the contiguous channel axis.
#include <ATen/Parallel.h>

#include "models/layers.h"
#include "models/mask_hash.h"

namespace liftkit::models {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// m: [V, V] for graph n at m + n * m_stride (m_stride 0: one matrix for all).
template <typename T>
__attribute__((always_inline)) inline void mix_forward(const T* m, int64_t m_stride, const T* x, T* out, int64_t n0, int64_t n1, int64_t v,
                 int64_t c) {
  for (int64_t n = n0; n < n1; ++n) {
    const T* mn = m + n * m_stride;
    const T* xn = x + n * v * c;
    T* on = out + n * v * c;
    for (int64_t i = 0; i < v; ++i) {
      T* o = on + i * c;
      for (int64_t k = 0; k < c; ++k) o[k] = T(0);
      for (int64_t j = 0; j < v; ++j) {
        const T w = mn[i * v + j];
        const T* xj = xn + j * c;
        for (int64_t k = 0; k < c; ++k) o[k] += w * xj[k];
      }
    }
  }
}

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

// grad_x[n, j] = sum_i M[n, i, j] g[n, i]; grad_m[n, i, j] = g[n, i] . x[n, j].
template <typename T>
__attribute__((always_inline)) inline void mix_backward(const T* m, int64_t m_stride, const T* x,
                                                        const T* g, T* gx, T* gm, int64_t n0,
                                                        int64_t n1, int64_t v, int64_t c) {
  for (int64_t n = n0; n < n1; ++n) {
    const T* mn = m + n * m_stride;
    const T* xn = x + n * v * c;
    const T* gn = g + n * v * c;
    T* gxn = gx + n * v * c;
    T* gmn = gm + n * v * v;
    for (int64_t k = 0; k < v * c; ++k) gxn[k] = T(0);
    for (int64_t i = 0; i < v; ++i) {
      const T* gi = gn + i * c;
      for (int64_t j = 0; j < v; ++j) {
        const T w = mn[i * v + j];
        T* gxj = gxn + j * c;
        for (int64_t k = 0; k < c; ++k) gxj[k] += w * gi[k];
        gmn[i * v + j] = dot(gi, xn + j * c, c);
      }
    }
  }
}

// float: compiled per instruction set (AVX-512 / AVX2 / baseline); double (tests) as is.
LIFTKIT_SIMD_CLONES void mix_forward_f(const float* m, int64_t ms, const float* x, float* o, int64_t n0,
                                       int64_t n1, int64_t v, int64_t c) {
  mix_forward<float>(m, ms, x, o, n0, n1, v, c);
}
LIFTKIT_SIMD_CLONES void mix_backward_f(const float* m, int64_t ms, const float* x, const float* g,
                                        float* gx, float* gm, int64_t n0, int64_t n1, int64_t v,
                                        int64_t c) {
  mix_backward<float>(m, ms, x, g, gx, gm, n0, n1, v, c);
}
void mix_forward_any(const float* m, int64_t ms, const float* x, float* o, int64_t n0, int64_t n1,
                     int64_t v, int64_t c) {
  mix_forward_f(m, ms, x, o, n0, n1, v, c);
}
void mix_forward_any(const double* m, int64_t ms, const double* x, double* o, int64_t n0, int64_t n1,
                     int64_t v, int64_t c) {
  mix_forward<double>(m, ms, x, o, n0, n1, v, c);
}
void mix_backward_any(const float* m, int64_t ms, const float* x, const float* g, float* gx, float* gm,
                      int64_t n0, int64_t n1, int64_t v, int64_t c) {
  mix_backward_f(m, ms, x, g, gx, gm, n0, n1, v, c);
}
void mix_backward_any(const double* m, int64_t ms, const double* x, const double* g, double* gx,
                      double* gm, int64_t n0, int64_t n1, int64_t v, int64_t c) {
  mix_backward<double>(m, ms, x, g, gx, gm, n0, n1, v, c);
}

// Graphs per parallel task: enough work (~V^2 C each) to amortise the task.
int64_t grain(int64_t v, int64_t c) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(1, v * v * c)); }

torch::Tensor forward_cpu(const torch::Tensor& m, const torch::Tensor& x) {
  const int64_t n = x.size(0), v = x.size(1), c = x.size(2);
  const int64_t ms = m.dim() == 2 ? 0 : v * v;
  torch::Tensor out = torch::empty_like(x);
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "mix_nodes", [&] {
    const scalar_t* mp = m.data_ptr<scalar_t>();
    const scalar_t* xp = x.data_ptr<scalar_t>();
    scalar_t* op = out.data_ptr<scalar_t>();
    at::parallel_for(0, n, grain(v, c), [&](int64_t n0, int64_t n1) {
      mix_forward_any(mp, ms, xp, op, n0, n1, v, c);
    });
  });
  return out;
}

struct MixNodesFn : public torch::autograd::Function<MixNodesFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& m, const torch::Tensor& x) {
    ctx->save_for_backward({m, x});
    return forward_cpu(m, x);
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& m = saved[0];
    const torch::Tensor& x = saved[1];
    const torch::Tensor g = grads[0].contiguous();
    const int64_t n = x.size(0), v = x.size(1), c = x.size(2);
    const int64_t ms = m.dim() == 2 ? 0 : v * v;
    torch::Tensor gx = torch::empty_like(x);
    torch::Tensor gm = torch::empty({n, v, v}, x.options());
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "mix_nodes_backward", [&] {
      const scalar_t* mp = m.data_ptr<scalar_t>();
      const scalar_t* xp = x.data_ptr<scalar_t>();
      const scalar_t* gp = g.data_ptr<scalar_t>();
      scalar_t* gxp = gx.data_ptr<scalar_t>();
      scalar_t* gmp = gm.data_ptr<scalar_t>();
      at::parallel_for(0, n, grain(v, c), [&](int64_t n0, int64_t n1) {
        mix_backward_any(mp, ms, xp, gp, gxp, gmp, n0, n1, v, c);
      });
    });
    return {m.dim() == 2 ? gm.sum(0) : gm, gx};
  }
};

}  // namespace

torch::Tensor mix_nodes(const torch::Tensor& m, const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3, "mix_nodes: x must be [N, V, C], got ", x.sizes());
  const int64_t n = x.size(0), v = x.size(1);
  TORCH_CHECK((m.dim() == 2 && m.size(0) == v && m.size(1) == v) ||
                  (m.dim() == 3 && m.size(0) == n && m.size(1) == v && m.size(2) == v),
              "mix_nodes: m must be [", v, ", ", v, "] or [", n, ", ", v, ", ", v, "], got ", m.sizes());
  const bool cpu = x.device().is_cpu() && m.device().is_cpu();
  // bf16 (train.precision = bf16): the float kernel after a cast of the bf16 operand(s),
  // against ATen's per-graph bf16 matmuls (where autocast would send matmul). The result
  // stays float32: the BatchNorm that follows in both attention families normalises
  // features that the (near-uniform) mixing has made alike across nodes, and bf16 rounding
  // of its input would be most of what it sees of their differences.
  if (cpu && (x.scalar_type() == torch::kBFloat16 || m.scalar_type() == torch::kBFloat16) &&
      (x.scalar_type() == torch::kBFloat16 || x.scalar_type() == torch::kFloat) &&
      (m.scalar_type() == torch::kBFloat16 || m.scalar_type() == torch::kFloat))
    return MixNodesFn::apply(m.to(torch::kFloat).contiguous(), x.to(torch::kFloat).contiguous());
  const bool kernel = cpu && x.scalar_type() == m.scalar_type() &&
                      (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kDouble);
  if (!kernel) return torch::matmul(m, x);  // CUDA and other dtypes: ATen's batched matmul
  return MixNodesFn::apply(m.contiguous(), x.contiguous());
}

}  // namespace liftkit::models
