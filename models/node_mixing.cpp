// mix_nodes: out[n] = M[n] x[n] for many tiny graphs (V = 3..17 nodes, C = 64..1024
// channels). ATen's bmm makes one BLAS call per graph here: measured ~0.5 s per training
// step of a 64-channel gcn_attention (6,912 graphs x 8 layers), against a few ms for these
// loops, which are axpys and dots over the contiguous channel axis.
#include <ATen/Parallel.h>

#include <algorithm>
#include <optional>
#include <vector>

#include "models/layers.h"
#include "models/mask_hash.h"

namespace liftkit::models {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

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

// mix_nodes_scaled, per graph: y = s * x (s: [V, C], or x itself when s is null), then
// out_i = sum_j M_ij y_j + g * x_i (g: [C], or no self term when null). y: scratch [V, C].
// With bn_a (inference only): then out_i = relu(out_i * bn_a_i + bn_b_i), bn_a/bn_b [V, C]
// (bn_stride = C) or [C] (bn_stride = 0).
template <typename T>
__attribute__((always_inline)) inline void scaled_forward(const T* m, int64_t m_stride, const T* x, const T* s,
                                                          const T* g, const T* bn_a, const T* bn_b,
                                                          int64_t bn_stride, T* out, T* y, int64_t n0, int64_t n1,
                                                          int64_t v, int64_t c) {
  for (int64_t n = n0; n < n1; ++n) {
    const T* mn = m + n * m_stride;
    const T* xn = x + n * v * c;
    T* on = out + n * v * c;
    const T* yn = xn;
    if (s) {
      for (int64_t k = 0; k < v * c; ++k) y[k] = s[k] * xn[k];
      yn = y;
    }
    for (int64_t i = 0; i < v; ++i) {
      T* o = on + i * c;
      const T* xi = xn + i * c;
      if (g) {
        for (int64_t k = 0; k < c; ++k) o[k] = g[k] * xi[k];
      } else {
        for (int64_t k = 0; k < c; ++k) o[k] = T(0);
      }
      for (int64_t j = 0; j < v; ++j) {
        const T w = mn[i * v + j];
        const T* yj = yn + j * c;
        for (int64_t k = 0; k < c; ++k) o[k] += w * yj[k];
      }
      if (bn_a) {
        const T* ai = bn_a + i * bn_stride;
        const T* bi = bn_b + i * bn_stride;
        for (int64_t k = 0; k < c; ++k) o[k] = std::max(o[k] * ai[k] + bi[k], T(0));
      }
    }
  }
}

// Its backward for graphs n0..n1, with h = M^T grad (scratch [V, C]):
// grad_x_j = s_j * h_j + g * grad_j; grad_M_ij = grad_i . y_j; and, summed into this chunk's
// accumulators, grad_s_j += h_j * x_j ([V, C]) and grad_g += sum_i grad_i * x_i ([C]).
template <typename T>
__attribute__((always_inline)) inline void scaled_backward(const T* m, int64_t m_stride, const T* x, const T* s,
                                                           const T* g, const T* grad, T* gx, T* gm, T* gs_acc,
                                                           T* gg_acc, T* y, T* h, int64_t n0, int64_t n1,
                                                           int64_t v, int64_t c) {
  for (int64_t n = n0; n < n1; ++n) {
    const T* mn = m + n * m_stride;
    const T* xn = x + n * v * c;
    const T* gn = grad + n * v * c;
    T* gxn = gx + n * v * c;
    T* gmn = gm + n * v * v;
    const T* yn = xn;
    if (s) {
      for (int64_t k = 0; k < v * c; ++k) y[k] = s[k] * xn[k];
      yn = y;
    }
    T* hn = s ? h : gxn;  // without a scale, grad_x is h itself
    for (int64_t k = 0; k < v * c; ++k) hn[k] = T(0);
    for (int64_t i = 0; i < v; ++i) {
      const T* gi = gn + i * c;
      for (int64_t j = 0; j < v; ++j) {
        const T w = mn[i * v + j];
        T* hj = hn + j * c;
        for (int64_t k = 0; k < c; ++k) hj[k] += w * gi[k];
        gmn[i * v + j] = dot(gi, yn + j * c, c);
      }
    }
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
    const int64_t chunks = reduction_chunks(n), per_chunk = (n + chunks - 1) / chunks;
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
      at::parallel_for(0, chunks, 1, [&](int64_t k0, int64_t k1) {
        std::vector<scalar_t> y(sp ? static_cast<size_t>(v * c) : 0), h(sp ? static_cast<size_t>(v * c) : 0);
        for (int64_t k = k0; k < k1; ++k) {
          const int64_t n0 = std::min(n, k * per_chunk), n1 = std::min(n, n0 + per_chunk);
          scaled_backward_any(mp, ms, xp, sp, gp, dp, gxp, gmp, gsp ? gsp + k * v * c : nullptr,
                              ggp ? ggp + k * c : nullptr, y.data(), h.data(), n0, n1, v, c);
        }
      });
    });
    return {m.dim() == 2 ? gm.sum(0) : gm, gx, has_s ? gs.sum(0) : torch::Tensor(),
            has_g ? gg.sum(0) : torch::Tensor()};
  }
};

void check_mix_args(const char* what, const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& node_scale,
                    const torch::Tensor& self_weight) {
  TORCH_CHECK(x.dim() == 3, what, ": x must be [N, V, C], got ", x.sizes());
  const int64_t n = x.size(0), v = x.size(1), c = x.size(2);
  TORCH_CHECK((m.dim() == 2 && m.size(0) == v && m.size(1) == v) ||
                  (m.dim() == 3 && m.size(0) == n && m.size(1) == v && m.size(2) == v),
              what, ": m must be [", v, ", ", v, "] or [", n, ", ", v, ", ", v, "], got ", m.sizes());
  TORCH_CHECK(!node_scale.defined() || (node_scale.dim() == 2 && node_scale.size(0) == v && node_scale.size(1) == c),
              what, ": node_scale must be [", v, ", ", c, "], got ", node_scale.sizes());
  TORCH_CHECK(!self_weight.defined() || (self_weight.dim() == 1 && self_weight.size(0) == c), what,
              ": self_weight must be [", c, "], got ", self_weight.sizes());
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
  TORCH_CHECK(!torch::GradMode::is_enabled() ||
                  std::none_of(operands.begin(), operands.end(),
                               [](const torch::Tensor& t) { return t.defined() && t.requires_grad(); }),
              "mix_nodes_scaled_affine_relu: inference only (an operand requires grad)");
  if (const auto type = kernel_type(operands)) {
    auto as = [&](const torch::Tensor& t) { return kernel_operand(t, x, *type); };
    return run_scaled_forward(as(m), as(x), as(node_scale), as(self_weight), as(scale), as(shift));
  }
  return torch::relu(mix_checked(m, x, node_scale, self_weight) * scale + shift);
}

}  // namespace liftkit::models
