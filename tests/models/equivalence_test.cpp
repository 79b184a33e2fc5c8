// The strided training model and the dilated dense model compute the same function on the
// same weights: outputs and gradients, causal or not, eval mode and train mode; and the
// dense model's folded-BN eval path agrees with its plain ATen reference.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/model.h"
#include "models/temporal_model.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

using test::random_input;
using test::small_config;

// Equal up to float rounding, relative to the larger of the two.
::testing::AssertionResult close(const torch::Tensor& a, const torch::Tensor& b,
                                 double rel = 1e-4) {
  if (a.sizes() != b.sizes()) {
    return ::testing::AssertionFailure() << "shapes " << a.sizes() << " vs " << b.sizes();
  }
  const double diff = (a - b).abs().max().item<double>();
  const double scale = std::max(a.abs().max().item<double>(), b.abs().max().item<double>());
  if (diff <= rel * scale + 1e-7) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max |a - b| = " << diff << " at scale " << scale;
}

struct Pair {
  LiftingModel dense{nullptr}, strided{nullptr};
};

Pair make_pair(const ModelConfig& cfg) {
  Pair p{make_model(cfg, Variant::Dense), make_model(cfg, Variant::Training)};
  test::randomise_batch_norms(*p.dense, 17);
  EXPECT_TRUE(test::copy_state(*p.dense, *p.strided));
  return p;
}

// y: the forward output; gradients of sum(y * v) for a fixed v.
void backward_projected(const torch::Tensor& y) {
  torch::manual_seed(99);
  (y * torch::randn_like(y)).sum().backward();
}

void expect_same_param_grads(const torch::nn::Module& a, const torch::nn::Module& b) {
  const auto ga = test::grads_by_name(a), gb = test::grads_by_name(b);
  ASSERT_EQ(ga.size(), gb.size());
  for (const auto& [name, g] : ga) EXPECT_TRUE(close(g, gb.at(name))) << name;
}

struct Case {
  std::vector<int64_t> widths;
  bool causal;
};
const std::vector<Case> kCases{
    {{3, 3, 3}, false}, {{3, 3, 3}, true}, {{5, 3}, false}, {{3, 5}, true}, {{1, 3, 3}, false}};

TEST(Equivalence, EvalOutputsAndGradients) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(::testing::Message() << "widths " << c.widths << " causal " << c.causal);
    const ModelConfig cfg = small_config(c.widths, c.causal, /*dropout=*/0.25);
    Pair p = make_pair(cfg);
    p.dense->eval();
    p.strided->eval();
    const int64_t r = p.dense->receptive_field();
    const torch::Tensor x = random_input(4, r, cfg, 3);
    const torch::Tensor xd = x.clone().requires_grad_(), xs = x.clone().requires_grad_();
    const torch::Tensor yd = p.dense->forward(xd), ys = p.strided->forward(xs);
    EXPECT_TRUE(close(yd, ys));
    backward_projected(yd);
    backward_projected(ys);
    expect_same_param_grads(*p.dense, *p.strided);
    EXPECT_TRUE(close(xd.grad(), xs.grad()));
  }
}

TEST(Equivalence, DenseSlidesTheTrainingModelOverLongSequences) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(::testing::Message() << "widths " << c.widths << " causal " << c.causal);
    const ModelConfig cfg = small_config(c.widths, c.causal);
    Pair p = make_pair(cfg);
    p.dense->eval();
    p.strided->eval();
    torch::NoGradGuard no_grad;
    const int64_t r = p.dense->receptive_field(), t = r + 13, b = 3;
    const torch::Tensor x = random_input(b, t, cfg, 4);
    const torch::Tensor yd = p.dense->forward(x);  // [B, 14, J, 3]
    std::vector<torch::Tensor> windows;
    for (int64_t i = 0; i + r <= t; ++i) windows.push_back(p.strided->forward(x.narrow(1, i, r)));
    EXPECT_TRUE(close(yd, torch::cat(windows, 1)));
  }
}

TEST(Equivalence, DenseFastPathMatchesAtenReference) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(::testing::Message() << "widths " << c.widths << " causal " << c.causal);
    const ModelConfig cfg = small_config(c.widths, c.causal);
    auto dense = make_model(cfg, Variant::Dense);
    test::randomise_batch_norms(*dense, 5);
    dense->eval();
    auto* impl = dense->as<TemporalModelImpl>();
    ASSERT_NE(impl, nullptr);
    const torch::Tensor x = random_input(2, dense->receptive_field() + 30, cfg, 6);
    const torch::Tensor want = impl->forward_reference(x);
    EXPECT_TRUE(close(dense->forward(x), want));  // with autograd: out-of-place ReLU, add
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(close(dense->forward(x), want));  // without: in-place ReLU and residual
  }
}

// In train mode BN normalises with batch statistics, and the dense model sees every
// intermediate frame while the strided one sees only the frames it needs. On inputs that
// are constant in time all frames of a layer are equal, the statistics agree, and both
// variants are the same function of the weights.
TEST(Equivalence, TrainModeWithoutDropoutOnTimeConstantInput) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(::testing::Message() << "widths " << c.widths << " causal " << c.causal);
    const ModelConfig cfg = small_config(c.widths, c.causal, /*dropout=*/0.0);
    Pair p = make_pair(cfg);
    p.dense->train();
    p.strided->train();
    const int64_t r = p.dense->receptive_field();
    const torch::Tensor x = random_input(6, 1, cfg, 7).expand({6, r, cfg.joints.num_joints_in, 2});
    const torch::Tensor yd = p.dense->forward(x), ys = p.strided->forward(x);
    EXPECT_TRUE(close(yd, ys));
    backward_projected(yd);
    backward_projected(ys);
    expect_same_param_grads(*p.dense, *p.strided);
    // Same batch means, so the same running means after the step.
    const auto bd = p.dense->named_buffers(), bs = p.strided->named_buffers();
    for (const auto& b : bd) {
      if (b.key().find("running_mean") != std::string::npos) {
        EXPECT_TRUE(close(b.value(), bs[b.key()])) << b.key();
      }
    }
  }
}

}  // namespace
}  // namespace liftkit::models
