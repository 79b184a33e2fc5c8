// Counter-based dropout and the channels-last convolutions against ATen's definitions.
#include "models/layers.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "core/error.h"
#include "models/precision.h"
#include "tests/models/gradcheck.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

using liftkit::testing::gradcheck;

TEST(Dropout, KeepRateIsOneMinusP) {
  for (double p : {0.1, 0.25, 0.5, 0.9}) {
    const torch::Tensor keep = dropout_keep_mask({1000, 1000}, p, /*seed=*/99);
    const double rate = keep.to(torch::kDouble).mean().item<double>();
    // Binomial sd at 1e6 draws is <= 5e-4; allow ~5 sd.
    EXPECT_NEAR(rate, 1.0 - p, 2.5e-3) << "p = " << p;
  }
}

TEST(Dropout, NeighboursAndSeedsAreUncorrelated) {
  const torch::Tensor a = dropout_keep_mask({1 << 20}, 0.5, 1).to(torch::kDouble);
  const torch::Tensor b = dropout_keep_mask({1 << 20}, 0.5, 2).to(torch::kDouble);
  // P(agree) = 0.5 for independent fair masks; sd ~ 5e-4.
  EXPECT_NEAR((a == b).to(torch::kDouble).mean().item<double>(), 0.5, 3e-3);
  const torch::Tensor next = a.narrow(0, 1, a.size(0) - 1);
  EXPECT_NEAR((a.narrow(0, 0, a.size(0) - 1) == next).to(torch::kDouble).mean().item<double>(), 0.5,
              3e-3);
}

TEST(Dropout, ScalesKeptByInverseKeepRate) {
  const double p = 0.25;
  const torch::Tensor x = torch::randn({64, 300});
  const torch::Tensor keep = dropout_keep_mask(x.sizes(), p, 5);
  const torch::Tensor y = hash_dropout_seeded(x, p, 5);
  EXPECT_TRUE(torch::allclose(y, torch::where(keep, x / (1 - p), torch::zeros_like(x))));
  const torch::Tensor r = relu_dropout_seeded(x, p, 5);
  EXPECT_TRUE(
      torch::allclose(r, torch::where(keep, torch::relu(x) / (1 - p), torch::zeros_like(x))));
}

// The backward of both against the same definition: the upstream gradient where the element
// was kept (and, for relu_dropout, positive), divided by the keep rate. Odd sizes.
TEST(Dropout, GradientsScaleKeptByInverseKeepRate) {
  torch::manual_seed(4);
  const double p = 0.3;
  const torch::Tensor x0 = torch::randn({67, 301}), u = torch::randn({67, 301});
  const torch::Tensor keep = dropout_keep_mask(x0.sizes(), p, 8);
  for (const bool relu : {false, true}) {
    const torch::Tensor x = x0.clone().requires_grad_();
    ((relu ? relu_dropout_seeded(x, p, 8) : hash_dropout_seeded(x, p, 8)) * u).sum().backward();
    const torch::Tensor passed = relu ? keep.logical_and(x0 > 0) : keep;
    EXPECT_TRUE(torch::allclose(x.grad(), torch::where(passed, u / (1 - p), torch::zeros_like(u))))
        << (relu ? "relu_dropout" : "hash_dropout");
  }
}

TEST(Dropout, EvalIsIdentity) {
  const torch::Tensor x = torch::randn({10, 20});
  EXPECT_TRUE(torch::equal(hash_dropout(x, 0.25, /*training=*/false), x));
  EXPECT_TRUE(torch::equal(relu_dropout(x, 0.25, /*training=*/false), torch::relu(x)));
  EXPECT_TRUE(torch::equal(hash_dropout(x, 0.0, /*training=*/true), x));
}

TEST(Dropout, SameTorchSeedSameMask) {
  const torch::Tensor x = torch::randn({128, 64});
  torch::manual_seed(7);
  const torch::Tensor a = hash_dropout(x, 0.3, /*training=*/true);
  const torch::Tensor a2 = hash_dropout(x, 0.3, /*training=*/true);
  torch::manual_seed(7);
  const torch::Tensor b = hash_dropout(x, 0.3, /*training=*/true);
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_FALSE(torch::equal(a, a2)) << "consecutive calls must draw fresh masks";
}

TEST(Dropout, NonContiguousInputUsesItsLogicalOrder) {
  const torch::Tensor x = torch::randn({30, 40}).t();  // [40, 30], transposed strides
  EXPECT_TRUE(
      torch::equal(hash_dropout_seeded(x, 0.5, 3), hash_dropout_seeded(x.contiguous(), 0.5, 3)));
}

TEST(Dropout, GradientMatchesFiniteDifferences) {
  const torch::Tensor x = torch::randn({6, 50}, torch::kDouble).requires_grad_();
  EXPECT_TRUE(gradcheck([](const auto& in) { return hash_dropout_seeded(in[0], 0.4, 11); }, {x}));
  EXPECT_TRUE(gradcheck([](const auto& in) { return relu_dropout_seeded(in[0], 0.4, 11); }, {x}));
}

TEST(Dropout, RejectsBadProbability) {
  const torch::Tensor x = torch::randn({4});
  EXPECT_THROW(hash_dropout(x, 1.0, /*training=*/true), c10::Error);
  EXPECT_THROW(relu_dropout(x, -0.1, /*training=*/true), c10::Error);
}

// rows [B*T, C] -> [B, C, T] for comparison with ATen's conv1d.
torch::Tensor to_channels_first(const torch::Tensor& rows, int64_t b) {
  return rows.reshape({b, -1, rows.size(1)}).permute({0, 2, 1});
}

// LIFTKIT_CPU_GEMM: the two names, unset or empty for the CPU's choice, and any other value
// an error that names the variable (not silently the default).
TEST(RowsMatmul, CpuGemmOverrideAcceptsTwoNamesAndRejectsTheRest) {
  EXPECT_EQ(detail::cpu_gemm_override("onednn"), std::optional<bool>(true));
  EXPECT_EQ(detail::cpu_gemm_override("openblas"), std::optional<bool>(false));
  EXPECT_EQ(detail::cpu_gemm_override(nullptr), std::nullopt);
  EXPECT_EQ(detail::cpu_gemm_override(""), std::nullopt);
  for (const char* bad : {"OpenBLAS", "mkl", "onednn "}) {
    try {
      detail::cpu_gemm_override(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const UsageError& e) {
      EXPECT_NE(std::string(e.what()).find("LIFTKIT_CPU_GEMM"), std::string::npos) << e.what();
    }
  }
}

// The number of images backward-weights sees the rows as: 1, or a power of two up to 1024
// that divides M into images of at least 128 rows, and 1 wherever K * N > 32768.
TEST(RowsMatmul, GradWeightImagesDivideTheRowsIntoImagesOf128OrMore) {
  for (int64_t m : {1, 37, 128, 255, 256, 1536, 2304, 4352, 17408, 52224, 117504, 156672, 470016, 1048576 * 3}) {
    for (const auto& [k, n] : std::vector<std::pair<int64_t, int64_t>>{{2, 64}, {192, 64}, {128, 256}, {256, 256}, {102, 1024}}) {
      SCOPED_TRACE(::testing::Message() << m << "x" << k << "x" << n);
      const int64_t images = detail::grad_weight_images(m, k, n);
      ASSERT_GE(images, 1);
      if (k * n > 32768) {
        EXPECT_EQ(images, 1);
        continue;
      }
      EXPECT_EQ(m % images, 0);
      EXPECT_LE(images, 1024);
      EXPECT_EQ(images & (images - 1), 0) << "not a power of two";
      if (images > 1) {
        EXPECT_GE(m / images, 128);
      }
      // The largest such count: twice as many would not divide M or leave images under 128 rows.
      if (images < 1024) {
        EXPECT_TRUE(m % (2 * images) != 0 || m / (2 * images) < 128);
      }
    }
  }
  EXPECT_EQ(detail::grad_weight_images(156672, 192, 64), 1024);  // GCNAttention's block 0: 153 rows each
  EXPECT_EQ(detail::grad_weight_images(1536, 64, 96), 8);
}

// rows_matmul's oneDNN route (1x1 convolutions on channels-last views) against ATen's mm,
// values and every gradient, at odd sizes (K on both sides of 1024), with and without bias,
// and at sizes that take each form of the two gradients (detail::grad_weight_as_forward,
// detail::grad_input_as_plain) and the other, and backward-weights over one image and over
// several (detail::grad_weight_images). The weight gradient is the same bits when repeated.
TEST(RowsMatmul, OnednnRouteEqualsMmInValueAndGradient) {
  torch::manual_seed(21);
  const std::vector<std::tuple<int64_t, int64_t, int64_t>> sizes{
      {37, 19, 23},   {301, 102, 70},  {130, 1030, 17}, {37, 2050, 513},
      {1031, 2048, 1024}, {600, 40, 1030}, {1536, 64, 96}, {4352, 72, 40}};
  int weight_forms[2] = {0, 0}, input_forms[2] = {0, 0}, image_forms[2] = {0, 0};
  for (const auto& [m, k, n] : sizes) {
    ++weight_forms[detail::grad_weight_as_forward(m, k, n)];
    ++input_forms[detail::grad_input_as_plain(m, k, n)];
    if (!detail::grad_weight_as_forward(m, k, n)) ++image_forms[detail::grad_weight_images(m, k, n) > 1];
  }
  ASSERT_TRUE(weight_forms[0] > 0 && weight_forms[1] > 0 && input_forms[0] > 0 && input_forms[1] > 0 &&
              image_forms[0] > 0 && image_forms[1] > 0)
      << "the sizes no longer cover both forms of each gradient";
  for (const auto& [m, k, n] : sizes) {
    for (bool with_bias : {false, true}) {
      SCOPED_TRACE(::testing::Message() << m << "x" << k << "x" << n << (with_bias ? " with bias" : ""));
      const torch::Tensor x0 = torch::randn({m, k}), w0 = torch::randn({n, k}) / std::sqrt(double(k)), b0 = torch::randn({n});
      const torch::Tensor g = torch::randn({m, n});
      auto x = x0.clone().requires_grad_(), w = w0.clone().requires_grad_(), b = b0.clone().requires_grad_();
      auto xr = x0.clone().requires_grad_(), wr = w0.clone().requires_grad_(), br = b0.clone().requires_grad_();
      const torch::Tensor got = detail::rows_matmul_onednn(x, w, with_bias ? b : torch::Tensor());
      const torch::Tensor want = with_bias ? torch::addmm(br, xr, wr.t()) : xr.mm(wr.t());
      ASSERT_EQ(got.sizes(), want.sizes());
      EXPECT_TRUE(got.is_contiguous());
      EXPECT_TRUE(torch::allclose(got, want, 1e-4, 1e-4));
      (got * g).sum().backward();
      (want * g).sum().backward();
      auto close = [](const torch::Tensor& a, const torch::Tensor& r) {  // relative to the largest entry
        return (a - r).abs().max().item<double>() <= 1e-5 * std::max(1.0, r.abs().max().item<double>());
      };
      EXPECT_TRUE(close(x.grad(), xr.grad()));
      EXPECT_TRUE(close(w.grad(), wr.grad()));
      if (with_bias) {
        EXPECT_TRUE(close(b.grad(), br.grad()));
      }
      const torch::Tensor w_grad = w.grad().clone();
      w.mutable_grad().zero_();
      (detail::rows_matmul_onednn(x, w, with_bias ? b : torch::Tensor()) * g).sum().backward();
      EXPECT_TRUE(torch::equal(w.grad(), w_grad)) << "the weight gradient changed when repeated";
      // The route rows_matmul takes on this CPU gives the same values too.
      EXPECT_TRUE(torch::allclose(rows_matmul(x0, w0, with_bias ? b0 : torch::Tensor()), want.detach(), 1e-4, 1e-4));
    }
  }
}

// The input gradient's copy of w^T by tiles against ATen's: the same tensor, for sizes
// under, at and over the 16 x 16 tile and not multiples of it, and a non-contiguous w.
TEST(RowsMatmul, TransposedEqualsATensTransposedCopy) {
  torch::manual_seed(5);
  for (const auto& [n, k] : std::vector<std::pair<int64_t, int64_t>>{
           {1, 1}, {3, 17}, {16, 16}, {17, 33}, {51, 128}, {128, 384}, {1024, 3072}, {301, 5}}) {
    const torch::Tensor w = torch::randn({n, k});
    const torch::Tensor got = detail::transposed(w);
    EXPECT_TRUE(got.is_contiguous());
    EXPECT_TRUE(torch::equal(got, w.t().contiguous())) << n << " x " << k;
  }
  const torch::Tensor wide = torch::randn({40, 20});
  EXPECT_TRUE(torch::equal(detail::transposed(wide.t()), wide));  // w given transposed: w^T is wide itself
  const torch::Tensor d = torch::randn({7, 9}, torch::kDouble);   // other types: ATen's copy
  EXPECT_TRUE(torch::equal(detail::transposed(d), d.t().contiguous()));
}

TEST(ChannelsLastConv, StridedMatchesConv1d) {
  const int64_t b = 3, t = 12, c_in = 5, c_out = 7, w = 3;
  const torch::Tensor x = torch::randn({b * t, c_in});
  const torch::Tensor weight = torch::randn({c_out, c_in, w});
  const torch::Tensor bias = torch::randn({c_out});
  const torch::Tensor want =
      torch::conv1d(to_channels_first(x, b), weight, bias, at::IntArrayRef{w});  // [B, C_out, T/w]
  const torch::Tensor got = strided_conv_rows(x, weight, bias);                  // [B*T/w, C_out]
  EXPECT_TRUE(torch::allclose(to_channels_first(got, b), want, 1e-4, 1e-5));
  EXPECT_THROW(strided_conv_rows(x.narrow(0, 0, 10), weight), c10::Error);
}

TEST(ChannelsLastConv, DilatedMatchesConv1dPerRow) {
  // [B, T, R, C_in]: R rows per frame (joints), each its own sequence for conv1d.
  const int64_t t = 25, r = 4, c_in = 5, c_out = 7, w = 3, d = 3;
  const torch::Tensor weight = torch::randn({c_out, c_in, w}), bias = torch::randn({c_out});
  for (int64_t b : {1, 3}) {
    const torch::Tensor x = torch::randn({b, t, r, c_in});
    const torch::Tensor per_row = x.permute({0, 2, 3, 1}).reshape({b * r, c_in, t});
    for (const torch::Tensor& bi : {bias, torch::Tensor()}) {
      const torch::Tensor want = torch::conv1d(per_row, weight, bi, at::IntArrayRef{1}, at::IntArrayRef{0}, at::IntArrayRef{d});  // [B*R, C_out, T_out]
      const int64_t t_out = want.size(2);
      const torch::Tensor got = dilated_conv_rows(x, weight, bi, d)            // [B*T_out*R, C_out]
                                    .view({b, t_out, r, c_out})
                                    .permute({0, 2, 3, 1})
                                    .reshape({b * r, c_out, t_out});
      EXPECT_TRUE(torch::allclose(got, want, 1e-4, 1e-5)) << "B " << b << " bias " << bi.defined();
    }
  }
  EXPECT_THROW(dilated_conv_rows(torch::randn({1, 6, r, c_in}), weight, bias, d), c10::Error);  // too short
  const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
  EXPECT_TRUE(gradcheck([](const auto& in) { return dilated_conv_rows(in[0], in[1], in[2], 2); },
                        {torch::randn({2, 7, 2, 3}, opts), torch::randn({4, 3, 2}, opts), torch::randn({4}, opts)}));
}

TEST(ChannelsLastConv, GradientsMatchFiniteDifferences) {
  const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
  const torch::Tensor x = torch::randn({12, 4}, opts);
  const torch::Tensor weight = torch::randn({5, 4, 3}, opts);
  const torch::Tensor bias = torch::randn({5}, opts);
  EXPECT_TRUE(gradcheck([](const auto& in) { return strided_conv_rows(in[0], in[1], in[2]); },
                        {x, weight, bias}));
}

// strided_conv_rows' tap-major weight node (a copy kernel each way) against the permuted
// copies it replaces: the same values and gradients bit for bit, fp32 and under bf16 autocast
// (where the weight is cast on the way), for the widths with a compile-time loop (2, 3, 5)
// and others, channel counts with and without a vector tail; finite differences in double.
TEST(ChannelsLastConv, TapMajorWeightEqualsThePermutedCopy) {
  for (const int64_t w : {2, 3, 4, 5, 7}) {
    for (const int64_t c_in : {5, 37, 64}) {
      for (const bool bf16 : {false, true}) {
        torch::manual_seed(11);
        const int64_t rows = 6 * w, c_out = 19;
        const torch::Tensor x0 = torch::randn({rows, c_in}), w0 = torch::randn({c_out, c_in, w});
        const torch::Tensor b0 = torch::randn({c_out}), v = torch::randn({rows / w, c_out});
        auto run = [&](bool kernel) {
          torch::Tensor x = x0.clone().requires_grad_(), weight = w0.clone().requires_grad_();
          torch::Tensor bias = b0.clone().requires_grad_(), y;
          {
            models::ScopedPrecision guard(bf16 ? models::Precision::kBf16 : models::Precision::kFp32, torch::kCPU);
            y = kernel ? strided_conv_rows(x, weight, bias)
                       : rows_matmul(x.reshape({rows / w, w * c_in}),
                                     weight.permute({0, 2, 1}).reshape({c_out, w * c_in}), bias);
          }
          (y.to(torch::kFloat) * v).sum().backward();
          return std::vector<torch::Tensor>{y.detach(), x.grad(), weight.grad(), bias.grad()};
        };
        const auto want = run(false), got = run(true);
        const char* names[] = {"y", "dx", "dweight", "dbias"};
        for (size_t i = 0; i < want.size(); ++i) {
          EXPECT_EQ(got[i].scalar_type(), want[i].scalar_type()) << names[i];
          EXPECT_TRUE(torch::equal(got[i], want[i])) << names[i] << " w " << w << " c_in " << c_in << " bf16 " << bf16;
        }
        EXPECT_TRUE(got[2].is_contiguous());
      }
    }
  }
  const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
  for (const int64_t w : {2, 4, 5})
    EXPECT_TRUE(gradcheck([](const auto& in) { return strided_conv_rows(in[0], in[1]); },
                          {torch::randn({3 * w, 4}, opts), torch::randn({5, 4, w}, opts)}))
        << "w " << w;
}

// The fused conv + residual node against the separate ops it replaces (issue 21): the same
// values and gradients bit for bit, in fp32 and under bf16 autocast, at odd sizes, with a
// gradient to both outputs or to one, and finite differences in double.
TEST(ChannelsLastConv, ConvWithResidualEqualsTheSeparateOps) {
  struct Case {
    int64_t rows, c_in, c_out, w, tap;
  };
  // C_in = 37 and 64 with W = 3 take the 16-channel vector path of the weight's tap copies
  // (37: two vectors, then 5 channels one by one), with bf16's rounding in vectors.
  for (const Case k : {Case{21, 5, 7, 3, 1}, Case{12, 9, 4, 3, 2}, Case{10, 6, 6, 1, 0}, Case{14, 3, 11, 7, 3},
                       Case{33, 37, 19, 3, 1}, Case{24, 64, 40, 3, 0}}) {
    for (const bool bf16 : {false, true}) {
      for (const int grads : {0, 1, 2}) {  // 0: both outputs, 1: conv only, 2: residual only
        torch::manual_seed(7);
        const torch::Tensor x0 = torch::randn({k.rows, k.c_in}), w0 = torch::randn({k.c_out, k.c_in, k.w});
        const torch::Tensor v = torch::randn({k.rows / k.w, k.c_out}), u = torch::randn({k.rows / k.w, k.c_in});
        auto run = [&](bool fused) {
          // A bf16 activation as the models have it (h is bf16 under autocast), fp32 weights.
          torch::Tensor x = (bf16 ? x0.to(torch::kBFloat16) : x0.clone()).requires_grad_();
          torch::Tensor weight = w0.clone().requires_grad_();
          torch::Tensor conv, res;
          {
            models::ScopedPrecision guard(bf16 ? models::Precision::kBf16 : models::Precision::kFp32, torch::kCPU);
            if (fused) {
              const auto both = strided_conv_rows_with_residual(x, weight, k.tap);
              conv = both.conv;
              res = both.residual;
            } else {  // the plain composition (strided_conv_rows' ATen form)
              conv = rows_matmul(x.reshape({k.rows / k.w, k.w * k.c_in}),
                                 weight.permute({0, 2, 1}).reshape({k.c_out, k.w * k.c_in}));
              res = x.view({k.rows / k.w, k.w, k.c_in}).select(1, k.tap);
            }
          }
          torch::Tensor loss = torch::zeros({}, torch::kFloat);
          if (grads != 2) loss = loss + (conv.to(torch::kFloat) * v).sum();
          if (grads != 1) loss = loss + (res.to(torch::kFloat) * u).sum();
          loss.backward();
          return std::vector<torch::Tensor>{conv.detach(), res.detach(), x.grad(),
                                            weight.grad().defined() ? weight.grad() : torch::zeros_like(weight)};
        };
        const auto want = run(false), got = run(true);
        const char* names[] = {"conv", "residual", "dx", "dweight"};
        for (size_t i = 0; i < want.size(); ++i) {
          EXPECT_EQ(got[i].scalar_type(), want[i].scalar_type()) << names[i];
          EXPECT_TRUE(torch::equal(got[i], want[i]))
              << names[i] << " rows " << k.rows << " w " << k.w << " bf16 " << bf16 << " grads " << grads
              << " max diff " << (got[i].to(torch::kFloat) - want[i].to(torch::kFloat)).abs().max().item<float>();
        }
        EXPECT_TRUE(got[1].is_contiguous());
      }
    }
  }
  const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
  EXPECT_TRUE(gradcheck(
      [](const auto& in) {
        const auto both = strided_conv_rows_with_residual(in[0], in[1], 2);
        return torch::cat({both.conv, both.residual}, 1);
      },
      {torch::randn({15, 4}, opts), torch::randn({5, 4, 3}, opts)}));
  EXPECT_THROW(strided_conv_rows_with_residual(torch::randn({10, 4}), torch::randn({5, 4, 3}), 1), c10::Error);
  EXPECT_THROW(strided_conv_rows_with_residual(torch::randn({9, 4}), torch::randn({5, 4, 3}), 3), c10::Error);
}

TEST(ChannelsLastConv, FoldedBatchNormEqualsEvalBatchNorm) {
  torch::nn::BatchNorm1d bn(6);
  {
    torch::NoGradGuard no_grad;
    bn->weight.uniform_(0.5, 2.0);
    bn->bias.normal_();
    bn->running_mean.normal_();
    bn->running_var.uniform_(0.5, 2.0);
  }
  bn->eval();
  const torch::Tensor x = torch::randn({2, 4, 20});  // [B, C_in, T]
  const torch::Tensor weight = torch::randn({6, 4, 3});
  const BatchNormAffine a = batch_norm_affine(bn);
  const torch::Tensor want = bn(torch::conv1d(x, weight));
  const torch::Tensor got = torch::conv1d(x, fold_scale(weight, a.scale), a.shift);
  EXPECT_TRUE(torch::allclose(got, want, 1e-4, 1e-5));
}

// at::parallel_for splits work only in code compiled with OpenMP. Without it (until the
// liftkit_openmp flags in CMakeLists.txt) every liftkit kernel ran on one thread whatever
// --threads said; a GCC build must spread them over the threads it is given.
TEST(KernelThreads, KernelsUseTheThreadsTheyAreGiven) {
  const int threads = at::get_num_threads();
  at::set_num_threads(2);
  const int with_two = kernel_threads();
  at::set_num_threads(1);
  const int with_one = kernel_threads();
  at::set_num_threads(threads);
#if defined(__GNUC__) && !defined(__clang__)
  EXPECT_EQ(with_two, 2);
#else
  EXPECT_EQ(with_two, 1);  // clang builds (sanitizers, fuzzing) keep the kernels serial
#endif
  EXPECT_EQ(with_one, 1);
}

// The fused rows BN against BatchNorm1d + relu + the same dropout mask, at widths where the
// kernels take rows in blocks (24, 2,050 features), one by one (200) and both (600: the
// statistics row by row, the backward in blocks); 300 rows leave rows over after the blocks.
TEST(FusedBatchNorm, MatchesBatchNorm1dReluDropout) {
  for (const int64_t c : {24, 200, 600, 2050})
  for (double p : {0.0, 0.3}) {
    SCOPED_TRACE(::testing::Message() << c << " features");
    torch::manual_seed(1);
    torch::nn::BatchNorm1d fused(torch::nn::BatchNorm1dOptions(c).momentum(0.2));
    torch::nn::BatchNorm1d ref(torch::nn::BatchNorm1dOptions(c).momentum(0.2));
    {
      torch::NoGradGuard no_grad;
      fused->weight.uniform_(0.5, 1.5);
      fused->bias.normal_();
      ref->weight.copy_(fused->weight);
      ref->bias.copy_(fused->bias);
    }
    const torch::Tensor x = (torch::randn({300, c}) * 2 + 3).requires_grad_();
    const torch::Tensor x2 = x.detach().clone().requires_grad_();
    torch::manual_seed(42);
    const torch::Tensor y = batch_norm_relu_dropout_rows(x, fused, p, /*training=*/true);
    torch::manual_seed(42);
    const uint64_t seed = p > 0 ? next_dropout_seed() : 0;
    torch::Tensor want = torch::relu(ref(x2));
    if (p > 0)
      want = torch::where(dropout_keep_mask(want.sizes(), p, seed), want / (1 - p),
                          torch::zeros_like(want));
    EXPECT_TRUE(torch::allclose(y, want, 1e-4, 1e-5)) << "p " << p;
    EXPECT_TRUE(torch::allclose(fused->running_mean, ref->running_mean, 1e-5, 1e-6));
    EXPECT_TRUE(torch::allclose(fused->running_var, ref->running_var, 1e-5, 1e-6));
    EXPECT_EQ(fused->num_batches_tracked.item<int64_t>(), 1);
    const torch::Tensor v = torch::randn_like(y);
    (y * v).sum().backward();
    (want * v).sum().backward();
    EXPECT_TRUE(torch::allclose(x.grad(), x2.grad(), 1e-3, 1e-5));
    EXPECT_TRUE(torch::allclose(fused->weight.grad(), ref->weight.grad(), 1e-3, 1e-4));
    EXPECT_TRUE(torch::allclose(fused->bias.grad(), ref->bias.grad(), 1e-3, 1e-4));
  }
}

// Without dropout and with it.
TEST(FusedBatchNorm, GradientMatchesFiniteDifferences) {
  for (double p : {0.0, 0.3}) {
    torch::nn::BatchNorm1d bn(6);
    bn->to(torch::kDouble);
    const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
    const torch::Tensor x = torch::randn({20, 6}, opts);
    const torch::Tensor gamma = torch::rand({6}, opts) + 0.5, beta = torch::randn({6}, opts);
    // The fused op reads bn->weight / bn->bias, so point them at the checked tensors; the
    // dropout mask is fixed by reseeding torch's generator before each evaluation.
    EXPECT_TRUE(gradcheck(
        [&](const std::vector<torch::Tensor>& in) {
          bn->weight = in[1];
          bn->bias = in[2];
          torch::manual_seed(3);
          return batch_norm_relu_dropout_rows(in[0], bn, p, /*training=*/true);
        },
        {x, gamma, beta}))
        << "p " << p;
  }
}

// Tap order's backward (its gradient read in tap order, dx in x's) by finite differences, in
// double, with per-joint features (c = parts * chunk).
TEST(FusedBatchNorm, TapOrderGradientMatchesFiniteDifferences) {
  const int64_t w = 3, parts = 2, chunk = 3, c = parts * chunk;
  torch::nn::BatchNorm1d bn(c);
  bn->to(torch::kDouble);
  const auto opts = torch::TensorOptions().dtype(torch::kDouble).requires_grad(true);
  const torch::Tensor x = torch::randn({4 * w, c}, opts);
  const torch::Tensor gamma = torch::rand({c}, opts) + 0.5, beta = torch::randn({c}, opts);
  EXPECT_TRUE(gradcheck(
      [&](const std::vector<torch::Tensor>& in) {
        bn->weight = in[1];
        bn->bias = in[2];
        return batch_norm_relu_rows_taps(in[0], bn, w, parts, chunk);
      },
      {x, gamma, beta}));
}

// The variance comes from one pass (E[x^2] - mean^2 in double): an input whose mean is
// 4,000 standard deviations away from 0 still normalises as BatchNorm1d's does.
TEST(FusedBatchNorm, OnePassVarianceHoldsForALargeMean) {
  torch::manual_seed(5);
  torch::nn::BatchNorm1d fused(16), ref(16);
  ref->to(torch::kDouble);  // the reference in double
  const torch::Tensor x = torch::randn({500, 16}) * 0.25 + 1000;
  const torch::Tensor y = batch_norm_relu_dropout_rows(x, fused, 0.0, /*training=*/true);
  const torch::Tensor want = torch::relu(ref(x.to(torch::kDouble)).to(torch::kFloat));
  EXPECT_TRUE(torch::allclose(y, want, 1e-3, 1e-3)) << (y - want).abs().max().item<float>();
  EXPECT_TRUE(torch::allclose(fused->running_var, ref->running_var.to(torch::kFloat), 1e-4, 1e-6));
}

// Tap order: the values, running statistics and every gradient are bit for bit those of the
// fused BN in x's layout followed by the permuted copy, for BN features of one chunk (c = L)
// and of several (c = P L, GCNAttention's per-joint BN), in float, double and bf16 (whose
// backward reads y, in tap order too), and in float and double within rounding of plain
// BatchNorm1d + ReLU + the permuted copy; BN in eval mode takes the composition.
TEST(FusedBatchNorm, TapOrderEqualsBnThenPermutedCopy) {
  const int64_t groups = 7, w = 3, parts = 4;
  // 5 and 20 features: the backward in row blocks; 130 row by row; 520 in blocks again.
  for (const int64_t chunk : {5, 130})
  for (const torch::ScalarType type : {torch::kFloat, torch::kDouble, torch::kBFloat16}) {
    for (const bool per_part : {false, true}) {
      SCOPED_TRACE(::testing::Message() << c10::toString(type) << (per_part ? " per part" : " per chunk") << ", chunk "
                                        << chunk);
      const int64_t c = per_part ? parts * chunk : chunk, n = groups * w * parts * chunk / c;
      const torch::ScalarType param_type = type == torch::kBFloat16 ? torch::kFloat : type;
      torch::manual_seed(8);
      torch::nn::BatchNorm1d bn_taps(torch::nn::BatchNorm1dOptions(c).momentum(0.3)), bn_ref(torch::nn::BatchNorm1dOptions(c).momentum(0.3));
      bn_taps->to(param_type);
      bn_ref->to(param_type);
      {
        torch::NoGradGuard no_grad;
        bn_taps->weight.uniform_(0.5, 1.5);
        bn_taps->bias.normal_();
        bn_ref->weight.copy_(bn_taps->weight);
        bn_ref->bias.copy_(bn_taps->bias);
      }
      const torch::Tensor x0 = (torch::randn({n, c}) * 2 + 0.5).to(type);
      const torch::Tensor x = x0.clone().requires_grad_(), xr = x0.clone().requires_grad_();
      const torch::Tensor got = batch_norm_relu_rows_taps(x, bn_taps, w, parts, chunk);
      const torch::Tensor want = batch_norm_relu_dropout_rows(xr, bn_ref, 0.0, /*training=*/true)
                                     .view({groups, w, parts, chunk})
                                     .permute({0, 2, 1, 3})
                                     .reshape({-1, chunk});
      ASSERT_EQ(got.sizes(), want.sizes());
      EXPECT_TRUE(torch::equal(got, want));
      EXPECT_GT((want > 0).sum().item<int64_t>(), 0);
      EXPECT_GT((want == 0).sum().item<int64_t>(), 0);  // the ReLU's both sides in the gradient
      EXPECT_TRUE(torch::equal(bn_taps->running_mean, bn_ref->running_mean));
      EXPECT_TRUE(torch::equal(bn_taps->running_var, bn_ref->running_var));
      const torch::Tensor v = torch::randn(want.sizes()).to(type);
      (got * v).sum().backward();
      (want * v).sum().backward();
      EXPECT_TRUE(torch::equal(x.grad(), xr.grad()));
      EXPECT_TRUE(torch::equal(bn_taps->weight.grad(), bn_ref->weight.grad()));
      EXPECT_TRUE(torch::equal(bn_taps->bias.grad(), bn_ref->bias.grad()));
      if (type != torch::kBFloat16) {
        // And within rounding of the plain composition: BatchNorm1d, ReLU, the permuted copy.
        torch::nn::BatchNorm1d bn_plain(torch::nn::BatchNorm1dOptions(c).momentum(0.3));
        bn_plain->to(param_type);
        {
          torch::NoGradGuard no_grad;
          bn_plain->weight.copy_(bn_ref->weight);
          bn_plain->bias.copy_(bn_ref->bias);
        }
        const torch::Tensor xp = x0.clone().requires_grad_();
        const torch::Tensor plain =
            torch::relu(bn_plain(xp)).view({groups, w, parts, chunk}).permute({0, 2, 1, 3}).reshape({-1, chunk});
        const double rtol = type == torch::kFloat ? 1e-4 : 1e-10, atol = type == torch::kFloat ? 1e-5 : 1e-12;
        EXPECT_TRUE(torch::allclose(got, plain, rtol, atol));
        EXPECT_TRUE(torch::allclose(bn_taps->running_mean, bn_plain->running_mean, rtol, atol));
        EXPECT_TRUE(torch::allclose(bn_taps->running_var, bn_plain->running_var, rtol, atol));
        (plain * v).sum().backward();
        const double grtol = type == torch::kFloat ? 1e-3 : 1e-9, gatol = type == torch::kFloat ? 1e-4 : 1e-11;
        EXPECT_TRUE(torch::allclose(x.grad(), xp.grad(), grtol, gatol));
        EXPECT_TRUE(torch::allclose(bn_taps->weight.grad(), bn_plain->weight.grad(), grtol, gatol));
        EXPECT_TRUE(torch::allclose(bn_taps->bias.grad(), bn_plain->bias.grad(), grtol, gatol));
      }
      // Eval mode: the running statistics, then the permuted copy.
      bn_taps->eval();
      bn_ref->eval();
      EXPECT_TRUE(torch::equal(batch_norm_relu_rows_taps(x0, bn_taps, w, parts, chunk),
                               torch::relu(bn_ref(x0.to(param_type))).to(type).view({groups, w, parts, chunk})
                                   .permute({0, 2, 1, 3})
                                   .reshape({-1, chunk})));
    }
  }
  torch::nn::BatchNorm1d bn(10);
  EXPECT_THROW(batch_norm_relu_rows_taps(torch::randn({12, 10}), bn, 3, 3, 4), c10::Error);   // 10 % 4
  EXPECT_THROW(batch_norm_relu_rows_taps(torch::randn({12, 10}), bn, 3, 3, 5), c10::Error);   // 24 chunks, not groups of 9
}

// train.sync_bn in one process: two ranks as two threads, each with half of every batch,
// joined by an all-reduce that sums what both pass in (a barrier per call, as a collective
// is; a rank that waits a minute for the other fails instead of hanging the test).
class TwoRankSum {
 public:
  void operator()(torch::Tensor& t) {
    std::unique_lock<std::mutex> lock(mu_);
    const int64_t round = round_;
    sum_ = arrived_ == 0 ? t.clone() : sum_ + t;
    if (++arrived_ == 2) {
      result_ = sum_;
      arrived_ = 0;
      ++round_;
      done_.notify_all();
    } else if (!done_.wait_for(lock, std::chrono::seconds(60), [&] { return round_ != round; })) {
      throw std::runtime_error("TwoRankSum: the other rank never joined the all-reduce");
    }
    t.copy_(result_);
  }

 private:
  std::mutex mu_;
  std::condition_variable done_;
  int arrived_ = 0;
  int64_t round_ = 0;
  torch::Tensor sum_, result_;
};

// batch_norm_rows (its LibTorch ops) and the fused kernel's sync branch against BatchNorm1d
// (then ReLU) on the whole batch, over two steps: each rank's output and dx are its rows of
// the whole batch's, the ranks' gamma and beta gradients sum to the whole batch's (the
// data-parallel step sums them), and every rank's running statistics are the whole batch's,
// with a momentum and as a cumulative average (momentum unset).
TEST(SyncBatchNorm, TwoRanksEqualBatchNorm1dOnTheWholeBatch) {
  const int64_t n = 74, half = n / 2, c = 23;  // 37 rows a rank: rows left after the blocks
  for (const bool fused : {false, true})
    for (const bool with_momentum : {true, false}) {
      SCOPED_TRACE(::testing::Message() << (fused ? "fused kernel" : "batch_norm_rows")
                                        << (with_momentum ? ", momentum 0.2" : ", cumulative average"));
      auto options = torch::nn::BatchNorm1dOptions(c);
      if (with_momentum)
        options.momentum(0.2);
      else
        options.momentum(c10::nullopt);
      torch::manual_seed(3);
      torch::nn::BatchNorm1d ref(options);
      std::vector<torch::nn::BatchNorm1d> ranks = {torch::nn::BatchNorm1d(options), torch::nn::BatchNorm1d(options)};
      {
        torch::NoGradGuard no_grad;
        ref->weight.uniform_(0.5, 1.5);
        ref->bias.normal_();
        for (auto& bn : ranks) {
          bn->weight.copy_(ref->weight);
          bn->bias.copy_(ref->bias);
        }
      }
      std::vector<torch::Tensor> xs, us, want_y, want_dx;
      for (int step = 0; step < 2; ++step) {
        xs.push_back(torch::randn({n, c}) * 2 + 3 + step);
        us.push_back(torch::randn({n, c}));
        const torch::Tensor x = xs.back().clone().requires_grad_();
        const torch::Tensor y = fused ? torch::relu(ref(x)) : ref(x);
        (y * us.back()).sum().backward();
        want_y.push_back(y.detach());
        want_dx.push_back(x.grad());
      }
      std::vector<std::vector<torch::Tensor>> got_y(2), got_dx(2);
      std::vector<std::string> errors(2);
      {
        auto sum = std::make_shared<TwoRankSum>();
        ScopedBatchNormSync sync([sum](torch::Tensor& t) { (*sum)(t); });
        auto rank = [&](int r) {
          try {
            for (int step = 0; step < 2; ++step) {
              const torch::Tensor x = xs[step].narrow(0, r * half, half).clone().requires_grad_();
              const torch::Tensor y = fused ? batch_norm_relu_dropout_rows(x, ranks[r], 0.0, /*training=*/true)
                                            : batch_norm_rows(x, ranks[r]);
              (y * us[step].narrow(0, r * half, half)).sum().backward();
              got_y[r].push_back(y.detach());
              got_dx[r].push_back(x.grad());
            }
          } catch (const std::exception& e) {
            errors[r] = e.what();
          }
        };
        std::thread first(rank, 0), second(rank, 1);
        first.join();
        second.join();
      }
      for (int r = 0; r < 2; ++r) {
        ASSERT_EQ(errors[r], "") << "rank " << r;
        ASSERT_EQ(got_y[r].size(), 2u);
        for (int step = 0; step < 2; ++step) {
          EXPECT_TRUE(torch::allclose(got_y[r][step], want_y[step].narrow(0, r * half, half), 1e-5, 1e-5))
              << "rank " << r << " step " << step << " output";
          EXPECT_TRUE(torch::allclose(got_dx[r][step], want_dx[step].narrow(0, r * half, half), 1e-5, 1e-5))
              << "rank " << r << " step " << step << " dx";
        }
        EXPECT_TRUE(torch::allclose(ranks[r]->running_mean, ref->running_mean, 1e-5, 1e-5)) << "rank " << r;
        EXPECT_TRUE(torch::allclose(ranks[r]->running_var, ref->running_var, 1e-5, 1e-5)) << "rank " << r;
        EXPECT_EQ(ranks[r]->num_batches_tracked.item<int64_t>(), 2) << "rank " << r;
      }
      EXPECT_TRUE(torch::allclose(ranks[0]->weight.grad() + ranks[1]->weight.grad(), ref->weight.grad(), 1e-4, 1e-4));
      EXPECT_TRUE(torch::allclose(ranks[0]->bias.grad() + ranks[1]->bias.grad(), ref->bias.grad(), 1e-4, 1e-4));
      if (fused) {
        EXPECT_GT((want_y[0] == 0).sum().item<int64_t>(), n * c / 10) << "the ReLU must clip";
      }
    }
}

TEST(FusedBatchNorm, EvalModeUsesRunningStatistics) {
  torch::nn::BatchNorm1d bn(8);
  {
    torch::NoGradGuard no_grad;
    bn->running_mean.normal_();
    bn->running_var.uniform_(0.5, 2);
  }
  bn->eval();
  const torch::Tensor x = torch::randn({10, 8});
  EXPECT_TRUE(torch::allclose(batch_norm_relu_dropout_rows(x, bn, 0.5, /*training=*/false),
                              torch::relu(bn(x))));
  EXPECT_EQ(bn->num_batches_tracked.item<int64_t>(), 0);
}

// batch_norm_batch (the frame attention layer's statistics) against its definition: the
// biased batch variance, a = gamma / sqrt(var + eps), b = beta - mean a, and the running
// statistics as BatchNorm1d's training step updates them (the unbiased variance), for float
// and double, odd row and feature counts, a momentum and a cumulative average.
TEST(FusedBatchNorm, BatchStatisticsEqualTheirDefinition) {
  for (const torch::ScalarType type : {torch::kFloat, torch::kDouble})
  for (const int64_t c : {7, 130})
  for (const bool cumulative : {false, true}) {
    SCOPED_TRACE(::testing::Message() << c10::toString(type) << ", " << c << " features"
                                      << (cumulative ? ", cumulative" : ", momentum 0.2"));
    torch::manual_seed(3);
    auto options = torch::nn::BatchNorm1dOptions(c).eps(1e-3);
    if (cumulative)
      options.momentum(c10::nullopt);
    else
      options.momentum(0.2);
    torch::nn::BatchNorm1d ours(options), ref(options);
    ours->to(type);
    ref->to(type);
    {
      torch::NoGradGuard no_grad;
      ours->weight.uniform_(0.5, 1.5);
      ours->bias.normal_();
      ours->running_mean.normal_();
      ours->running_var.uniform_(0.5, 2);
    }
    ASSERT_TRUE(test::copy_state(*ours, *ref));
    const double rtol = type == torch::kFloat ? 1e-5 : 1e-12, atol = type == torch::kFloat ? 1e-6 : 1e-13;
    for (int step = 0; step < 2; ++step) {  // the second step of a cumulative average weighs by 1/2
      const torch::Tensor x = (torch::randn({301, c}) * 3 + 2).to(type);
      torch::Tensor a, b, mean, invstd;
      {
        torch::NoGradGuard no_grad;
        const double factor = count_batch_norm_batch(ours);
        const BatchNormBatch got = batch_norm_batch(x, ours->weight, ours->bias, ours->running_mean,
                                                    ours->running_var, factor, ours->options.eps());
        EXPECT_EQ(got.rows, 301);
        a = got.a, b = got.b, mean = got.mean, invstd = got.invstd;
        ref(x);  // the training step's running statistics
      }
      const torch::Tensor xd = x.to(torch::kDouble);
      const torch::Tensor want_mean = xd.mean(0), var = xd.var(0, /*unbiased=*/false);
      const torch::Tensor want_invstd = torch::rsqrt(var + 1e-3);
      const torch::Tensor want_a = ours->weight.to(torch::kDouble) * want_invstd;
      const torch::Tensor want_b = ours->bias.to(torch::kDouble) - want_mean * want_a;
      EXPECT_EQ(a.scalar_type(), type);
      EXPECT_TRUE(torch::allclose(mean.to(torch::kDouble), want_mean, rtol, atol));
      EXPECT_TRUE(torch::allclose(invstd.to(torch::kDouble), want_invstd, rtol, atol));
      EXPECT_TRUE(torch::allclose(a.to(torch::kDouble), want_a, rtol, atol));
      EXPECT_TRUE(torch::allclose(b.to(torch::kDouble), want_b, rtol, atol));
      EXPECT_TRUE(torch::allclose(ours->running_mean, ref->running_mean, rtol, atol));
      EXPECT_TRUE(torch::allclose(ours->running_var, ref->running_var, rtol, atol));
      EXPECT_EQ(ours->num_batches_tracked.item<int64_t>(), step + 1);
    }
  }
  torch::nn::BatchNorm1d bn(6);
  const auto run = [&](const torch::Tensor& x) {
    torch::NoGradGuard no_grad;
    return batch_norm_batch(x, bn->weight, bn->bias, bn->running_mean, bn->running_var, 0.1, 1e-5);
  };
  EXPECT_THROW(run(torch::randn({1, 6})), c10::Error);                           // one row: no variance
  EXPECT_THROW(run(torch::randn({6, 4}).t()), c10::Error);                       // not contiguous
  EXPECT_THROW(run(torch::randn({4, 5})), c10::Error);                           // 5 features, not 6
  EXPECT_THROW(run(torch::randn({4, 6}).to(torch::kBFloat16)), c10::Error);      // bf16 rows
}

}  // namespace
}  // namespace liftkit::models
