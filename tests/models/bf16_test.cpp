// bf16 (train.precision = bf16): the hand-written kernels on bfloat16 storage against their
// float path on the same (bf16-rounded) values, and every family's forward under
// ScopedPrecision against its fp32 forward.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <tuple>

#include "models/layers.h"
#include "models/model.h"
#include "models/precision.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

torch::Tensor bf16(const torch::Tensor& t) { return t.to(torch::kBFloat16); }
torch::Tensor f32(const torch::Tensor& t) { return t.to(torch::kFloat); }

// Largest |a - b| relative to the largest |b|.
double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor bd = b.to(torch::kDouble);
  return (a.to(torch::kDouble) - bd).abs().max().item<double>() / bd.abs().max().item<double>();
}

// |a - b| relative to |b| (Frobenius norms).
double norm_relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor bd = b.to(torch::kDouble);
  return ((a.to(torch::kDouble) - bd).norm() / bd.norm()).item<double>();
}

TEST(Bf16Precision, ParsesBothNamesAndRefusesOthers) {
  EXPECT_EQ(parse_precision("fp32"), Precision::kFp32);
  EXPECT_EQ(parse_precision("bf16"), Precision::kBf16);
  EXPECT_THROW(parse_precision("fp16"), std::exception);
  EXPECT_STREQ(precision_name(Precision::kBf16), "bf16");
}

TEST(Bf16Precision, GuardTurnsAutocastOnAndRestoresIt) {
  const auto a = torch::randn({8, 8});
  EXPECT_EQ(a.mm(a).scalar_type(), torch::kFloat);
  {
    ScopedPrecision guard(Precision::kBf16, torch::kCPU);
    EXPECT_EQ(a.mm(a).scalar_type(), torch::kBFloat16);
    {
      ScopedPrecision inner(Precision::kFp32, torch::kCPU);  // fp32 changes nothing
      EXPECT_EQ(a.mm(a).scalar_type(), torch::kBFloat16);
    }
  }
  EXPECT_EQ(a.mm(a).scalar_type(), torch::kFloat);
}

// Relu + dropout and plain dropout compute v * mask in float and round once: on bf16 input
// they must equal the float kernel's result on the same values, rounded to bf16, exactly
// (same seed, so the same mask), forward and backward.
TEST(Bf16Kernels, DropoutEqualsTheFloatKernelRounded) {
  torch::manual_seed(1);
  const torch::Tensor x = bf16(torch::randn({300, 70}));
  const torch::Tensor g = bf16(torch::randn({300, 70}));
  for (bool relu : {false, true}) {
    const torch::Tensor xb = x.clone().requires_grad_(true), xf = f32(x).requires_grad_(true);
    const torch::Tensor yb = relu ? relu_dropout_seeded(xb, 0.25, 99) : hash_dropout_seeded(xb, 0.25, 99);
    const torch::Tensor yf = relu ? relu_dropout_seeded(xf, 0.25, 99) : hash_dropout_seeded(xf, 0.25, 99);
    ASSERT_EQ(yb.scalar_type(), torch::kBFloat16);
    EXPECT_TRUE(torch::equal(yb, bf16(yf))) << "relu " << relu;
    yb.backward(g);
    yf.backward(f32(g));
    ASSERT_EQ(xb.grad().scalar_type(), torch::kBFloat16);
    EXPECT_TRUE(torch::equal(xb.grad(), bf16(xf.grad()))) << "relu " << relu;
    // The mask really drops about p of the elements (not a pass-through).
    const double dropped = (yf == 0).to(torch::kDouble).mean().item<double>();
    EXPECT_GT(dropped, relu ? 0.55 : 0.2);
  }
}

// The fused BN + ReLU + dropout on bf16 rows: statistics (in double from the bf16 values)
// and running statistics as the float kernel's on the same values; output and dx within
// bf16 rounding; dgamma / dbeta float32.
TEST(Bf16Kernels, FusedBatchNormMatchesTheFloatKernel) {
  // The kernel's paths by feature count (fused_bn.cpp's row_blocks_pay): C = 40 in blocks of
  // 4 rows throughout, C = 200 row by row throughout, C = 600 row by row in the statistics
  // and in blocks in the backward, C = 2050 in blocks again; odd row counts leave rows after
  // the last block; p = 0 takes the form without a mask.
  struct Case {
    int64_t n, c;
    double p;
  };
  for (const Case k : {Case{512, 40, 0.25}, Case{301, 200, 0.25}, Case{301, 600, 0.0}, Case{97, 2050, 0.25}}) {
    const std::string where = "n " + std::to_string(k.n) + ", c " + std::to_string(k.c) + ", p " + std::to_string(k.p);
    torch::manual_seed(2);
    const torch::Tensor x = bf16(torch::randn({k.n, k.c}) * 3 + 1);
    const torch::Tensor g = bf16(torch::randn({k.n, k.c}));
    torch::nn::BatchNorm1d bn_b(k.c), bn_f(k.c);
    {
      torch::NoGradGuard no_grad;
      bn_b->weight.uniform_(0.5, 1.5);
      bn_b->bias.normal_(0, 0.3);
      bn_f->weight.copy_(bn_b->weight);
      bn_f->bias.copy_(bn_b->bias);
    }
    const torch::Tensor xb = x.clone().requires_grad_(true), xf = f32(x).requires_grad_(true);
    torch::manual_seed(5);  // the same dropout seed for both
    const torch::Tensor yb = batch_norm_relu_dropout_rows(xb, bn_b, k.p, true);
    torch::manual_seed(5);
    const torch::Tensor yf = batch_norm_relu_dropout_rows(xf, bn_f, k.p, true);
    ASSERT_EQ(yb.scalar_type(), torch::kBFloat16) << where;
    EXPECT_EQ(bn_b->running_mean.scalar_type(), torch::kFloat) << where;
    EXPECT_TRUE(torch::allclose(bn_b->running_mean, bn_f->running_mean, 1e-6, 1e-6)) << where;
    EXPECT_TRUE(torch::allclose(bn_b->running_var, bn_f->running_var, 1e-6, 1e-6)) << where;
    // The same values in, the same float arithmetic: the output is the float one rounded once.
    EXPECT_TRUE(torch::equal(yb, bf16(yf))) << where;
    const double zeros = (yf == 0).to(torch::kDouble).mean().item<double>();
    EXPECT_GT(zeros, k.p > 0 ? 0.55 : 0.3) << where << ": relu and mask at work";
    yb.backward(g);
    yf.backward(f32(g));
    ASSERT_EQ(xb.grad().scalar_type(), torch::kBFloat16) << where;
    ASSERT_EQ(bn_b->weight.grad().scalar_type(), torch::kFloat) << where;
    EXPECT_LT(relative_error(xb.grad(), xf.grad()), 2e-2) << where;
    EXPECT_LT(relative_error(bn_b->weight.grad(), bn_f->weight.grad()), 1e-5) << where;
    EXPECT_LT(relative_error(bn_b->bias.grad(), bn_f->bias.grad()), 1e-5) << where;
  }
}

// dilated_conv_rows under autocast (GCNAttention's dense temporal convs in bf16): the
// first tap through autocast's addmm, the later ones added in place in bf16. Its output is
// bf16 and within bf16 rounding of conv1d in fp32, at odd sizes and with the tap loop over
// more than one sequence; the gradients of the fp32 input, weight and bias come back fp32
// and close to fp32's.
TEST(Bf16Kernels, DilatedConvRowsUnderAutocastIsCloseToFp32Conv1d) {
  const int64_t t = 31, r = 5, c_in = 37, c_out = 19, w = 3, d = 3;
  torch::manual_seed(4);
  const torch::Tensor weight0 = torch::randn({c_out, c_in, w}) * 0.2, bias0 = torch::randn({c_out});
  for (const int64_t b : {1, 2}) {
    SCOPED_TRACE(::testing::Message() << "B " << b);
    const torch::Tensor x0 = torch::randn({b, t, r, c_in});
    const torch::Tensor x = x0.clone().requires_grad_(), weight = weight0.clone().requires_grad_(),
                        bias = bias0.clone().requires_grad_();
    torch::Tensor got;
    {
      ScopedPrecision guard(Precision::kBf16, torch::kCPU);
      got = dilated_conv_rows(x, weight, bias, d);  // [B * T_out * R, C_out]
    }
    ASSERT_EQ(got.scalar_type(), torch::kBFloat16);
    const torch::Tensor xf = x0.clone().requires_grad_(), wf = weight0.clone().requires_grad_(),
                        bf = bias0.clone().requires_grad_();
    const torch::Tensor per_row = xf.permute({0, 2, 3, 1}).reshape({b * r, c_in, t});
    const torch::Tensor want = torch::conv1d(per_row, wf, bf, at::IntArrayRef{1}, at::IntArrayRef{0},
                                             at::IntArrayRef{d});  // [B * R, C_out, T_out]
    const int64_t t_out = want.size(2);
    ASSERT_EQ(got.size(0), b * t_out * r);
    const torch::Tensor got_cf =
        f32(got).view({b, t_out, r, c_out}).permute({0, 2, 3, 1}).reshape({b * r, c_out, t_out});
    // Bounds about twice what the same ops give in python3-torch (0.46-0.49% at most, 0.33% in
    // norm, for the output; 0.20-0.39% and 0.23-0.42% for the gradients): an offset of 0.05
    // (2.2% in norm) or a scale of 1.01 (1.07%) fails them.
    EXPECT_LT(relative_error(got_cf, want), 1e-2);
    EXPECT_LT(norm_relative_error(got_cf, want), 6e-3);
    EXPECT_GT(relative_error(got_cf, want), 0.0);  // bf16 really ran
    const torch::Tensor g = torch::randn(want.sizes());
    (got_cf * g).sum().backward();
    (want * g).sum().backward();
    ASSERT_EQ(x.grad().scalar_type(), torch::kFloat);
    ASSERT_EQ(weight.grad().scalar_type(), torch::kFloat);
    ASSERT_EQ(bias.grad().scalar_type(), torch::kFloat);
    for (const auto& [name, ours, fp32] : {std::tuple{"x", x.grad(), xf.grad()}, std::tuple{"weight", weight.grad(), wf.grad()},
                                           std::tuple{"bias", bias.grad(), bf.grad()}}) {
      EXPECT_LT(relative_error(ours, fp32), 1e-2) << name;
      EXPECT_LT(norm_relative_error(ours, fp32), 8e-3) << name;
    }
  }
}

TEST(Bf16Kernels, NodeMixingOfBf16MatchesFloat) {
  torch::manual_seed(3);
  const torch::Tensor m = torch::softmax(torch::randn({50, 5, 5}), -1), x = bf16(torch::randn({50, 5, 24}));
  const torch::Tensor out = mix_nodes(m, x);
  ASSERT_EQ(out.scalar_type(), torch::kFloat);
  EXPECT_LT(relative_error(out, torch::matmul(m, f32(x))), 1e-2);
}

ModelConfig tiny(const std::string& family) { return test::tiny_config(family, 64, 64); }

class Bf16Family : public ::testing::TestWithParam<std::string> {};

INSTANTIATE_TEST_SUITE_P(EveryFamily, Bf16Family, ::testing::ValuesIn(model_families()),
                         [](const auto& info) { return info.param; });

// The Dense (eval) model under ScopedPrecision: within bf16's ~3 significant digits of
// the fp32 output, yet not identical to it (bf16 really ran), parameters untouched.
TEST_P(Bf16Family, DenseForwardIsCloseToFp32) {
  const ModelConfig cfg = tiny(GetParam());
  torch::manual_seed(11);
  auto model = make_model(cfg, Variant::Dense);
  test::randomise_batch_norms(*model, 12);
  model->eval();
  const torch::Tensor x = test::random_input(2, model->receptive_field() + 20, cfg, 13);
  torch::NoGradGuard no_grad;
  const torch::Tensor full = model->forward(x);
  torch::Tensor low;
  {
    ScopedPrecision guard(Precision::kBf16, torch::kCPU);
    low = model->forward(x);
  }
  EXPECT_EQ(low.sizes(), full.sizes());
  const double err = relative_error(low, full);
  EXPECT_LT(err, 3e-2) << GetParam();
  EXPECT_GT(err, 1e-5) << GetParam() << ": the guard did not change the arithmetic";
  for (const auto& p : model->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat);
}

// The Training model in training mode (batch statistics, the fused kernels), forward and
// backward: output close to fp32's, every gradient float32 and pointing the same way.
// The attention families at initialisation are ill-conditioned on random input (measured:
// rounding only the input to bf16 moves gcn_attention's fp32 output by 3.4%,
// graph_attention's by 0.3%), so their bounds are looser; a wrong cast (bits read as the
// wrong type, a skipped layer) gives errors of order 1 and cosines near 0 in every family.
// gcn_attention's self term starts with channels of gamma near -1, where M Z + gamma Z is a
// difference of nearly equal rows (the joint's neighbourhood minus itself): bf16's rounding
// of Z dominates those few parameters' gradients at initialisation (measured: cosines 0.02-0.29
// for 3 of its 57 tensors), so only their sign is held per tensor; the mean stays bounded.
TEST_P(Bf16Family, TrainingForwardAndGradientsAreCloseToFp32) {
  const bool attention = GetParam() != "videopose3d";
  const double max_error = attention ? 0.25 : 5e-2;
  const double min_cosine = GetParam() == "gcn_attention" ? 0.0 : attention ? 0.3 : 0.98;
  const double min_mean_cosine = attention ? 0.75 : 0.99;
  const ModelConfig cfg = tiny(GetParam());
  torch::manual_seed(21);
  auto a = make_model(cfg, Variant::Training);
  auto b = make_model(cfg, Variant::Training);
  ASSERT_TRUE(test::copy_state(*a, *b));
  a->train();
  b->train();
  const torch::Tensor x = test::random_input(64, a->receptive_field(), cfg, 22);
  const torch::Tensor full = a->forward(x);
  torch::Tensor low;
  {
    ScopedPrecision guard(Precision::kBf16, torch::kCPU);
    low = b->forward(x);
  }
  EXPECT_LT(relative_error(low, full), max_error) << GetParam();
  EXPECT_GT(relative_error(low, full), 1e-5) << GetParam();
  full.pow(2).sum().backward();
  f32(low).pow(2).sum().backward();
  const auto ga = test::grads_by_name(*a), gb = test::grads_by_name(*b);
  double cosine_sum = 0;
  for (const auto& [name, g] : ga) {
    const torch::Tensor& h = gb.at(name);
    ASSERT_EQ(h.scalar_type(), torch::kFloat) << name;
    const double cosine = (g * h).sum().item<double>() / (g.norm().item<double>() * h.norm().item<double>() + 1e-30);
    EXPECT_GT(cosine, min_cosine) << GetParam() << " " << name;
    cosine_sum += cosine;
  }
  EXPECT_GT(cosine_sum / static_cast<double>(ga.size()), min_mean_cosine) << GetParam();
  for (const auto& buffer : b->buffers()) {
    if (buffer.is_floating_point()) {
      EXPECT_EQ(buffer.scalar_type(), torch::kFloat);
    }
  }
}

}  // namespace
}  // namespace liftkit::models
