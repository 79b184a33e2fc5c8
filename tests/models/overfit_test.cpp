// A tiny training variant memorises a fixed batch: Adam drives the MPJPE-style loss
// (mean per-joint Euclidean error) down by a large factor within a few dozen steps.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/model.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

torch::Tensor mpjpe(const torch::Tensor& pred, const torch::Tensor& target) {
  return (pred - target).norm(2, /*dim=*/-1).mean();  // [B, 1, J, 3] -> scalar
}

TEST(Overfit, TinyModelMemorisesAFixedBatch) {
  ModelConfig cfg = test::small_config({3, 3}, /*causal=*/false, /*dropout=*/0.0);
  cfg.get<models::VideoPose3DOptions>().channels = 32;
  torch::manual_seed(0);
  auto model = make_model(cfg, Variant::Training);
  model->train();
  const torch::Tensor x = test::random_input(32, model->receptive_field(), cfg, 1);
  // Targets are a fixed smooth function of the centre frame, so there is something to fit.
  const torch::Tensor lift = torch::randn({2 * cfg.joints.num_joints_in, 3 * cfg.joints.num_joints_out}) * 0.3;
  const torch::Tensor centre = x.select(1, model->pad()).reshape({32, -1});
  const torch::Tensor target = torch::tanh(centre.mm(lift)).view({32, 1, cfg.joints.num_joints_out, 3});

  torch::optim::Adam opt(model->parameters(), torch::optim::AdamOptions(3e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 60; ++step) {
    opt.zero_grad();
    const torch::Tensor loss = mpjpe(model->forward(x), target);
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
  }
  EXPECT_LT(last, first / 20) << "first " << first << " last " << last;
}

}  // namespace
}  // namespace liftkit::models
