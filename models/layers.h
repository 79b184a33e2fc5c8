// Building blocks the model families share: a cheap counter-based dropout, a fused
// training-mode batch norm + ReLU + dropout, the channels-last ("rows": [N, C]) strided
// convolution that runs the training model as plain matrix products, and BN folding.
#pragma once

#include <optional>

#include <torch/torch.h>

#include <cstdint>
#include <functional>

namespace liftkit::models {

// ---- Threads ----------------------------------------------------------------------
// The kernels below split their work with at::parallel_for, which is a header template:
// it only runs in parallel where the code that calls it was compiled with OpenMP
// (CMakeLists.txt, liftkit_openmp). How many of at::get_num_threads() threads those
// kernels actually use: that count in a GCC build, 1 in one without OpenMP (clang's).
int kernel_threads();

// ---- Dropout ----------------------------------------------------------------------
// The keep mask is a hash of (seed, flat element index): no RNG state per element, so a
// [9216, 1024] dropout takes ~7 ms on 2 cores against ~87 ms for torch::dropout (measured),
// and backward regenerates it from the seed instead of storing it. In training the seed
// is drawn from torch's default CPU generator, so torch::manual_seed() makes runs
// reproducible. CUDA tensors fall back to torch::dropout.

// The next dropout seed, drawn from torch's default CPU generator.
uint64_t next_dropout_seed();

// keep[i] = hash(seed, i) >= p * 2^32, over the flat index of a contiguous tensor of
// `shape`. Returns a kBool tensor; exposed for tests and for the kernels' own checks.
torch::Tensor dropout_keep_mask(at::IntArrayRef shape, double p, uint64_t seed);

// x: any shape (float/double). Returns x * keep / (1 - p) with the mask above; identity
// when !training or p == 0. Differentiable (custom autograd function).
torch::Tensor hash_dropout(const torch::Tensor& x, double p, bool training);
torch::Tensor hash_dropout_seeded(const torch::Tensor& x, double p, uint64_t seed);

// relu(x) then dropout, fused in one pass; backward needs only the output.
torch::Tensor relu_dropout(const torch::Tensor& x, double p, bool training);
torch::Tensor relu_dropout_seeded(const torch::Tensor& x, double p, uint64_t seed);

// Training-mode BatchNorm1d over rows, ReLU and dropout fused into one forward pass and
// two backward passes (batch statistics in double); updates bn's running statistics and
// batch count exactly as BatchNorm1d::forward does. Falls back to bn(x), relu, dropout when
// bn is in eval mode or x is not a float/double CPU tensor.
// x: [N, C] with C = bn's num_features -> [N, C].
torch::Tensor batch_norm_relu_dropout_rows(const torch::Tensor& x, torch::nn::BatchNorm1d& bn,
                                           double p, bool training);

// Whether batch_norm_relu_dropout_rows takes the fused path: training-mode BN with affine
// parameters and running statistics, on a CPU float/double/bf16 tensor of the BN's type.
bool fused_bn_applies(const torch::Tensor& x, const torch::nn::BatchNorm1d& bn);

// For a kernel that normalises rows itself (frame_attention_bn_relu_dropout): the batch
// statistics of x [N, C] as batch_norm_relu_dropout_rows computes them (double sums over
// row chunks added in chunk order), with the running statistics updated as it does
// (`momentum` from count_batch_norm_batch); bn(x) = x * a + b. Contiguous CPU float or
// double x of weight's type; no batch_norm_sync() (its callers take the composition then).
struct BatchNormBatch {
  torch::Tensor mean, invstd;  // [C]: what the backward needs
  torch::Tensor a, b;          // [C]
  int64_t rows = 0;
};
BatchNormBatch batch_norm_batch(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                torch::Tensor running_mean, torch::Tensor running_var, double momentum, double eps);

// relu(bn(x)) as batch_norm_relu_dropout_rows(x, bn, 0, training) computes it, written in
// tap order for a strided conv over groups of w: the output's memory is relu(bn(x)) viewed
// [G, w, parts, chunk] with the axes w and parts swapped, [G * parts * w, chunk] (GCNAttention's
// temporal taps: frames [B * T', w] of [J, C] rows -> [B * T', J, w] rows of C). The fused
// path writes that order directly and reads its gradient from it (no permuted copy either
// way); the values are bit for bit the composition's.
torch::Tensor batch_norm_relu_rows_taps(const torch::Tensor& x, torch::nn::BatchNorm1d& bn, int64_t w,
                                        int64_t parts, int64_t chunk);

// ---- BatchNorm across data-parallel ranks (train.sync_bn) --------------------------
// Sums `t` in place over every rank (an all-reduce). The trainer installs one for a
// data-parallel run with train.sync_bn; training-mode BatchNorm then normalises with the
// statistics of all ranks' rows, and its backward all-reduces the sums that dx needs.
using AllReduceSum = std::function<void(torch::Tensor&)>;

// The installed all-reduce, or nullptr (statistics per process, the default).
const AllReduceSum* batch_norm_sync();

// Installs `sync` for the process for the lifetime of the object (forward and backward of
// every step run inside it); the previous one is restored after it.
class ScopedBatchNormSync {
 public:
  explicit ScopedBatchNormSync(AllReduceSum sync);
  ~ScopedBatchNormSync();
  ScopedBatchNormSync(const ScopedBatchNormSync&) = delete;
  ScopedBatchNormSync& operator=(const ScopedBatchNormSync&) = delete;

 private:
  AllReduceSum sync_;
  const AllReduceSum* previous_;
};

// bn(x) for rows x [N, C], except that in training with a batch_norm_sync() installed the
// statistics are those of every rank's rows (LibTorch ops with a differentiable
// all-reduce: any device, any floating type) -> [N, C].
torch::Tensor batch_norm_rows(const torch::Tensor& x, torch::nn::BatchNorm1d& bn);

// BatchNorm1d::forward's bookkeeping for one training batch, for the kernels that update the
// running statistics themselves: counts the batch (num_batches_tracked += 1) and returns the
// factor of the update running = (1 - f) running + f batch: the momentum, or without one
// 1 / batches so far (a running average).
double count_batch_norm_batch(torch::nn::BatchNorm1d& bn);

// ---- Graph mixing ----------------------------------------------------------------
// out[n] = m[n] x[n] for N small graphs of V nodes with C channels each, as the attention
// families need it (V = 3..17). A CPU kernel with its own backward (ATen's bmm makes one BLAS
// call per graph, ~100x slower here); other devices use torch::matmul.
// m: [N, V, V], or [V, V] shared by all graphs; x: [N, V, C] -> [N, V, C].
torch::Tensor mix_nodes(const torch::Tensor& m, const torch::Tensor& x);

// GCNAttention's graph conv after X W, in one pass with its own backward (no [N, V, C]
// temporaries for the products): out[n, i] = sum_j m[n, i, j] (s_j * x[n, j]) + g * x[n, i],
// with node_scale s: [V, C] (per-node, per-channel; undefined = ones) and self_weight g:
// [C] (undefined = no self term). Same m and x shapes and devices as mix_nodes.
torch::Tensor mix_nodes_scaled(const torch::Tensor& m, const torch::Tensor& x, const torch::Tensor& node_scale,
                               const torch::Tensor& self_weight);

// GCNAttention's whole graph conv after the projection z = x W, as one node with its own
// backward: M = softmax_j(Atten + IntrinA + A) (each term undefined = off; Atten from
// e_ij = LeakyReLU(a_l . z_i + a_r . z_j), a = [a_l, a_r] [2C], or its row softmax with
// attention_softmax), then mix_nodes_scaled(M, z, node_scale, self_weight). Equal to
// graph_conv_mixing followed by mix_nodes_scaled (tests/models), but per graph, in one
// pass over z and the output: the backward carries the gradient of M through both
// softmaxes and the LeakyReLU to the scores and adds their share of grad z in the same
// pass, where autograd writes an [N, V, C] outer product and adds it to the mixing's. It
// saves M [N, V, V] and z only. The parameter gradients are summed per chunk of graphs in
// chunk order (independent of the thread count). z: [N, V, C]; IntrinA, A: [V, V].
// Returns an undefined tensor where the kernel does not apply (not on the CPU, or a type
// other than float / bf16 / double): callers compose the ATen ops then.
torch::Tensor graph_conv_fused(const torch::Tensor& z, const torch::Tensor& intrinsic, const torch::Tensor& a,
                               const torch::Tensor& adjacency, double negative_slope, bool attention_softmax,
                               const torch::Tensor& node_scale, const torch::Tensor& self_weight);

// The frame-field attention block (graph_attention.h) in the same node: M =
// softmax_j(softmax_j(e) * IntrinA), or softmax_j(e) without IntrinA (intrinsic undefined),
// then M x; a = [a_l, a_r] [2C] must be defined. Equal to mix_nodes(frame_field_mixing(x,
// intrinsic, a, slope), x) (tests/models), without autograd's [N, V, C] outer product for
// the scores' gradient and the add of its two gradients of x. x: [N, V, C]; IntrinA
// [V, V]. Undefined where the kernel does not apply (as graph_conv_fused).
torch::Tensor frame_field_attention_fused(const torch::Tensor& x, const torch::Tensor& intrinsic,
                                          const torch::Tensor& a, double negative_slope);

// A frame-field attention layer of training as one node: relu_dropout(frame-field
// attention (as frame_field_attention_fused) of batch_norm_rows(rows, bn)), with the BN's
// batch statistics as batch_norm_relu_dropout_rows computes them (and its running
// statistics updated so), where the composition writes and reads back the BN's and the
// attention's outputs: per graph of `frames` rows, normalised in cache, mixed, ReLU'd and
// masked; its backward recomputes the normalised rows and goes back through the mask, the
// attention and the BN's sums in one pass, then dx in a second. rows: [N * frames, C], a
// [2C], IntrinA [frames, frames] or undefined. Undefined where it does not apply: bn not
// training (or without affine parameters or running statistics), rows not CPU float or
// double of the BN's type (bf16 runs), a batch_norm_sync() installed; callers compose then.
// The seeded form fixes the dropout seed (tests); the other draws one as relu_dropout does.
torch::Tensor frame_attention_bn_relu_dropout(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                              const torch::Tensor& intrinsic, const torch::Tensor& a,
                                              double negative_slope, int64_t frames, double p);
torch::Tensor frame_attention_bn_relu_dropout_seeded(const torch::Tensor& rows, torch::nn::BatchNorm1d& bn,
                                                     const torch::Tensor& intrinsic, const torch::Tensor& a,
                                                     double negative_slope, int64_t frames, double p, uint64_t seed);

// Inference only (no autograd; refused when an operand requires grad): the graph conv
// and the inference-mode BatchNorm and ReLU that follow it, in one pass over the output:
// relu(mix_nodes_scaled(m, x, node_scale, self_weight) * scale + shift), with scale and
// shift [V, C] (a BN feature per node and channel) or [C] (shared by the nodes).
torch::Tensor mix_nodes_scaled_affine_relu(const torch::Tensor& m, const torch::Tensor& x,
                                           const torch::Tensor& node_scale, const torch::Tensor& self_weight,
                                           const torch::Tensor& scale, const torch::Tensor& shift);

// ---- Channels-last convolution and BN folding -------------------------------------
// A sequence batch [B, T, C] flattened to rows [B*T, C]. Weights stay in Conv1d layout
// [C_out, C_in, W] so that both model variants share parameter names and shapes.

// x [M, K] @ w^T (w [N, K]) + bias ([N] or undefined), differentiable: the training
// models' matmuls. fp32 on a CPU with AVX-512 runs the forward and both gradients
// through oneDNN (as 1x1 convolutions on channels-last views, no copies), where it is
// about 1.5-2x as fast as OpenBLAS; everything else (bf16 autocast, CUDA, AVX2 CPUs) is
// ATen's mm. LIFTKIT_CPU_GEMM=openblas|onednn overrides the CPU choice.
torch::Tensor rows_matmul(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias = {});
namespace detail {
// rows_matmul's oneDNN route whatever the CPU (float CPU tensors; for tests).
torch::Tensor rows_matmul_onednn(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias = {});
// Which oneDNN form rows_matmul_onednn's gradients take for x [M, K], w [N, K] (a fixed rule
// from measured shapes, so a build and thread count give the same bits on every run): the
// weight gradient as a forward convolution over the rows instead of backward-weights, and
// the input gradient with w as a plain image and g as the kernel instead of g's rows with a
// copy of w^T. See conv_rows.cpp for the figures.
bool grad_weight_as_forward(int64_t m, int64_t k, int64_t n);
bool grad_input_as_plain(int64_t m, int64_t k, int64_t n);
// w [N, K] -> w^T [K, N], contiguous (w.t().contiguous(); float CPU tensors by tiles, the
// rest through ATen). The copy onednn_grad_input makes; exposed for tests.
torch::Tensor transposed(const torch::Tensor& w);
// How many channels-last images backward-weights sees the M rows as (1, or a power of two
// up to 1024 that divides M with at least 128 rows each; > 1 only where K * N <= 32768).
int64_t grad_weight_images(int64_t m, int64_t k, int64_t n);
// LIFTKIT_CPU_GEMM's value: true "onednn", false "openblas", nullopt unset or empty (the
// CPU decides); any other value throws UsageError naming the variable.
std::optional<bool> cpu_gemm_override(const char* value);
}  // namespace detail

// Conv with stride == kernel width W: a free reshape to [N/W, W*C_in] and one matmul.
// x: [N, C_in] contiguous, N % W == 0; weight: [C_out, C_in, W]; bias: [C_out] or
// undefined. Returns [N/W, C_out].
torch::Tensor strided_conv_rows(const torch::Tensor& x, const torch::Tensor& weight,
                                const torch::Tensor& bias = {});

// strided_conv_rows(x, weight) and the residual the strided stack adds after it, row `tap`
// of every group of W rows of x ([N/W, C_in], a copy), in one autograd node: backward adds
// the residual's gradient into the conv's input gradient in place, where separately
// autograd would build a zero-filled [N, C_in] scatter for the residual and add it to the
// conv's. The values and gradients equal the separate ops' bit for bit (the same GEMMs in
// the same layouts, the same casts as autocast's; tests/models/layers_test.cpp). No bias.
struct ConvAndResidual {
  torch::Tensor conv;      // [N/W, C_out]
  torch::Tensor residual;  // [N/W, C_in]
};
ConvAndResidual strided_conv_rows_with_residual(const torch::Tensor& x, const torch::Tensor& weight, int64_t tap);

// A dilated conv over frames of rows grouped as [B, T, R, C_in] (R rows per frame, e.g.
// joints), as W accumulated GEMMs on views of x instead of one GEMM on gathered taps:
// out[b, t, r] = bias + sum_k weight[:, :, k] x[b, t + k * dilation, r]. x contiguous;
// weight [C_out, C_in, W]; bias [C_out] or undefined. Returns rows [B * T_out * R, C_out],
// T_out = T - (W - 1) * dilation. Differentiable (used by the Dense variants' evaluation).
torch::Tensor dilated_conv_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                int64_t dilation);

// Inference-mode batch norm as an affine map: y = x * scale + shift, both [C], from the
// running statistics. Folding scale into a preceding conv weight makes BN free.
struct BatchNormAffine {
  torch::Tensor scale;  // [C] = gamma / sqrt(running_var + eps)
  torch::Tensor shift;  // [C] = beta - running_mean * scale
};
BatchNormAffine batch_norm_affine(const torch::nn::BatchNorm1d& bn);

// weight [C_out, C_in, W] scaled per output channel by scale [C_out].
torch::Tensor fold_scale(const torch::Tensor& weight, const torch::Tensor& scale);

}  // namespace liftkit::models
