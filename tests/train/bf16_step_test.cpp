// train_step with Precision::kBf16: the forward in bfloat16, everything the optimizer
// touches in float32; the loss and the update close to the fp32 step's; steps still learn.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "data/sampler.h"
#include "models/precision.h"
#include "tests/train/test_util.h"
#include "train/step.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

struct StepSetup {
  RunConfig config = testing::tiny_config();
  data::Dataset dataset = testing::tiny_dataset();
  models::ModelConfig model_cfg;
  data::SequenceSet set;
  StepSetup() {
    config.model.get<models::VideoPose3DOptions>().channels = 64;
    model_cfg = model_config_for(config, dataset);
    set = data::prepare_sequences(dataset, split_options(config, false), "tiny");
  }
  models::LiftingModel model() const {
    torch::manual_seed(config.train.seed);
    auto m = models::make_model(model_cfg, models::Variant::Training);
    m->train();
    return m;
  }
  data::Batch batch(const models::LiftingModel& m) const {
    data::ChunkSampler sampler(set, chunk_options(config, *m));
    sampler.start_epoch();
    data::Batch b;
    EXPECT_TRUE(sampler.next(b));
    return b;
  }
};

torch::optim::Adam adam(const models::LiftingModel& m) {
  return torch::optim::Adam(m->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
}

TEST(Bf16Step, KeepsFloat32StateAndAStepCloseToFp32) {
  const StepSetup s;
  auto a = s.model(), b = s.model();
  auto opt_a = adam(a), opt_b = adam(b);
  data::Batch batch = s.batch(a);
  std::vector<torch::Tensor> before;
  for (const auto& p : a->parameters()) before.push_back(p.detach().clone());
  torch::manual_seed(99);  // the same dropout masks in both steps
  const double loss_a = train_step(a, opt_a, batch, torch::kCPU);
  torch::manual_seed(99);
  const double loss_b = train_step(b, opt_b, batch, torch::kCPU, nullptr, nullptr, models::Precision::kBf16);
  // The same weights and batch: the losses differ by bf16 rounding only (~3 digits), but do differ.
  EXPECT_NEAR(loss_b, loss_a, 0.01 * loss_a);
  EXPECT_NE(loss_b, loss_a) << "the bf16 step ran in fp32";

  const auto pa = a->parameters(), pb = b->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pb.size(); ++i) {
    ASSERT_EQ(pb[i].scalar_type(), torch::kFloat);
    ASSERT_TRUE(pb[i].grad().defined());
    ASSERT_EQ(pb[i].grad().scalar_type(), torch::kFloat);
    // Adam's first step moves every weight by about lr * sign(g): both steps move the
    // weights the same way (bf16 gradients have the same signs almost everywhere).
    const torch::Tensor da = pa[i].detach() - before[i], db = pb[i].detach() - before[i];
    const double agree = (da * db > 0).to(torch::kDouble).mean().item<double>();
    EXPECT_GT(agree, 0.9) << "parameter " << i;
  }
  for (const auto& item : opt_b.state()) {
    const auto& st = static_cast<const torch::optim::AdamParamState&>(*item.second);
    EXPECT_EQ(st.exp_avg().scalar_type(), torch::kFloat);
    EXPECT_EQ(st.exp_avg_sq().scalar_type(), torch::kFloat);
    EXPECT_EQ(st.max_exp_avg_sq().scalar_type(), torch::kFloat);
  }
  EXPECT_EQ(opt_b.state().size(), pb.size());
  for (const auto& buffer : b->buffers()) {
    if (buffer.is_floating_point()) {
      EXPECT_EQ(buffer.scalar_type(), torch::kFloat);
    }
  }
}

TEST(Bf16Step, StepsLowerTheLoss) {
  const StepSetup s;
  auto m = s.model();
  auto opt = adam(m);
  data::Batch batch = s.batch(m);
  const double first = train_step(m, opt, batch, torch::kCPU, nullptr, nullptr, models::Precision::kBf16);
  double last = first;
  for (int i = 0; i < 40; ++i)
    last = train_step(m, opt, batch, torch::kCPU, nullptr, nullptr, models::Precision::kBf16);
  EXPECT_LT(last, 0.5 * first) << "first " << first;
}

}  // namespace
}  // namespace liftkit::train
