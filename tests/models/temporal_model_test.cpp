// The VideoPose3D family's structure: shapes, parameter counts and names, derived
// geometry, FLOPs, config validation and set_bn_momentum.
#include "models/temporal_model.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "models/model.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

using test::random_input;
using test::small_config;

ModelConfig paper_config(std::vector<int64_t> widths) {
  ModelConfig cfg;  // 17 joints in and out, 1024 channels
  cfg.get<models::VideoPose3DOptions>().filter_widths = std::move(widths);
  return cfg;
}

TEST(TemporalModel, ParameterCountsMatchThePaper) {
  for (Variant v : {Variant::Dense, Variant::Training}) {
    EXPECT_EQ(count_parameters(*make_model(paper_config({3, 3, 3}), v)), 8555571);
    EXPECT_EQ(count_parameters(*make_model(paper_config({3, 3, 3, 3, 3}), v)), 16952371);
  }
}

TEST(TemporalModel, ReceptiveFieldPadAndShift) {
  auto m = make_model(paper_config({3, 3, 3, 3}), Variant::Dense);
  EXPECT_EQ(m->receptive_field(), 81);
  EXPECT_EQ(m->pad(), 40);
  EXPECT_EQ(m->causal_shift(), 0);
  auto c = make_model(small_config({3, 5}, /*causal=*/true), Variant::Training);
  EXPECT_EQ(c->receptive_field(), 15);
  EXPECT_EQ(c->causal_shift(), 7);
}

TEST(TemporalModel, DenseOutputShapes) {
  const ModelConfig cfg = small_config({3, 3, 3});
  for (bool causal : {false, true}) {
    ModelConfig c = cfg;
    c.get<models::VideoPose3DOptions>().causal = causal;
    auto m = make_model(c, Variant::Dense);
    for (bool train : {true, false}) {
      m->train(train);
      for (int64_t t : {27, 28, 40, 101}) {
        const torch::Tensor y = m->forward(random_input(2, t, c, 1));
        EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, t - 26, c.joints.num_joints_out, 3}))
            << "T " << t << " train " << train << " causal " << causal;
      }
    }
  }
}

TEST(TemporalModel, TrainingOutputShapeAndInputChecks) {
  const ModelConfig cfg = small_config({3, 3});
  auto m = make_model(cfg, Variant::Training);
  EXPECT_EQ(m->forward(random_input(5, 9, cfg, 1)).sizes(),
            (std::vector<int64_t>{5, 1, cfg.joints.num_joints_out, 3}));
  EXPECT_THROW(m->forward(random_input(5, 10, cfg, 1)), c10::Error);  // T must equal R
  auto d = make_model(cfg, Variant::Dense);
  EXPECT_THROW(d->forward(random_input(1, 8, cfg, 1)), c10::Error);  // T < R
  EXPECT_THROW(d->forward(torch::zeros({1, 9, cfg.joints.num_joints_in, 3})), c10::Error);
}

TEST(TemporalModel, StateDictNamesAndShapesAreTheSameInBothVariants) {
  const ModelConfig cfg = paper_config({3, 3, 3});
  auto dense = make_model(cfg, Variant::Dense);
  auto strided = make_model(cfg, Variant::Training);
  auto shapes = [](const torch::nn::Module& m) {
    std::map<std::string, std::vector<int64_t>> out;
    for (const auto& p : m.named_parameters()) out["p:" + p.key()] = p.value().sizes().vec();
    for (const auto& b : m.named_buffers()) out["b:" + b.key()] = b.value().sizes().vec();
    return out;
  };
  const auto d = shapes(*dense);
  EXPECT_EQ(d, shapes(*strided));
  // The checkpoint / ONNX keys, as in the reference implementation.
  const std::map<std::string, std::vector<int64_t>> expected_params{
      {"p:expand_conv.weight", {1024, 34, 3}},
      {"p:expand_bn.weight", {1024}},
      {"p:expand_bn.bias", {1024}},
      {"p:layers_conv.0.weight", {1024, 1024, 3}},
      {"p:layers_conv.1.weight", {1024, 1024, 1}},
      {"p:layers_conv.2.weight", {1024, 1024, 3}},
      {"p:layers_conv.3.weight", {1024, 1024, 1}},
      {"p:shrink.weight", {51, 1024, 1}},
      {"p:shrink.bias", {51}}};
  for (const auto& [name, shape] : expected_params) {
    ASSERT_TRUE(d.count(name)) << name;
    EXPECT_EQ(d.at(name), shape) << name;
  }
  for (int i = 0; i < 4; ++i) {
    for (const char* s : {"weight", "bias"}) {
      EXPECT_TRUE(d.count("p:layers_bn." + std::to_string(i) + "." + s));
    }
    for (const char* s : {"running_mean", "running_var", "num_batches_tracked"}) {
      EXPECT_TRUE(d.count("b:layers_bn." + std::to_string(i) + "." + s));
    }
  }
  EXPECT_EQ(d.size(), 9u + 4u * 2 + 5u * 3);  // convs + BN affine + BN buffers
}

TEST(TemporalModel, FlopsAreAnalytic) {
  const ModelConfig cfg = paper_config({3, 3, 3});
  // 2 x MACs: expand 9 frames x 1024 x 34 x 3, block 1 at 3 frames, block 2 at 1 frame
  // (1024^2 x 3 + 1024^2 each), shrink 51 x 1024.
  const double expand = 1024.0 * 34 * 3, block = 1024.0 * 1024 * 4, shrink = 51.0 * 1024;
  EXPECT_DOUBLE_EQ(training_flops_per_frame(cfg), 2 * (9 * expand + 3 * block + block + shrink));
  EXPECT_NEAR(training_flops_per_frame(cfg) / 1e6, 35.5, 0.1);
  EXPECT_DOUBLE_EQ(dense_flops_per_frame(cfg), 2 * (expand + 2 * block + shrink));
}

TEST(TemporalModel, InvalidConfigsAreRejected) {
  auto message_of = [](const ModelConfig& cfg) -> std::string {
    try {
      make_model(cfg, Variant::Dense);
    } catch (const UsageError& e) {
      return e.what();
    }
    return "no error";
  };
  EXPECT_NE(message_of(small_config({3, 4, 3})).find("filter_widths[1] = 4"), std::string::npos);
  EXPECT_NE(message_of(small_config({2})).find("odd"), std::string::npos);
  EXPECT_NE(message_of(small_config({3, -1})).find("filter_widths[1]"), std::string::npos);
  EXPECT_NE(message_of(small_config({})).find("at least one"), std::string::npos);
  ModelConfig c = small_config();
  c.get<models::VideoPose3DOptions>().channels = 0;
  EXPECT_NE(message_of(c).find("channels"), std::string::npos);
  c = small_config();
  c.get<models::VideoPose3DOptions>().dropout = 1.0;
  EXPECT_NE(message_of(c).find("dropout"), std::string::npos);
  c = small_config();
  c.joints.num_joints_in = 0;
  EXPECT_NE(message_of(c).find("num_joints_in"), std::string::npos);
  // Width 1 is odd and allowed: a per-frame layer.
  EXPECT_EQ(make_model(small_config({1, 3}), Variant::Dense)->receptive_field(), 3);
}

TEST(TemporalModel, SetBnMomentumReachesEveryBatchNorm) {
  for (Variant v : {Variant::Dense, Variant::Training}) {
    auto m = make_model(small_config({3, 3, 3}), v);
    m->set_bn_momentum(0.37);
    int n = 0;
    for (const auto& sub : m->modules(/*include_self=*/false)) {
      if (const auto* bn = sub->as<torch::nn::BatchNorm1dImpl>()) {
        ASSERT_TRUE(bn->options.momentum().has_value());
        EXPECT_DOUBLE_EQ(*bn->options.momentum(), 0.37);
        ++n;
      }
    }
    EXPECT_EQ(n, 5);
  }
  // And it takes effect: one training step from zero running mean moves it by momentum.
  const ModelConfig cfg = small_config({3});
  auto m = make_model(cfg, Variant::Training);
  m->set_bn_momentum(0.5);
  m->train();
  const torch::Tensor x = random_input(8, 3, cfg, 2);
  m->forward(x);
  auto* bn = m->named_modules()["expand_bn"]->as<torch::nn::BatchNorm1dImpl>();
  auto* conv = m->named_modules()["expand_conv"]->as<torch::nn::Conv1dImpl>();
  const torch::Tensor pre = torch::conv1d(x.reshape({8, 3, -1}).permute({0, 2, 1}), conv->weight);
  EXPECT_TRUE(torch::allclose(bn->running_mean, 0.5 * pre.mean(at::IntArrayRef{0, 2}), 1e-4, 1e-6));
}

// Dropout masks come from torch's generator: the same seed replays the same training
// forward pass, a different one does not.
TEST(TemporalModel, TrainingDropoutIsReproducibleFromTheTorchSeed) {
  const ModelConfig cfg = small_config({3, 3}, /*causal=*/false, /*dropout=*/0.25);
  for (Variant v : {Variant::Training, Variant::Dense}) {
    auto m = make_model(cfg, v);
    m->train();
    const torch::Tensor x = random_input(4, 9, cfg, 3);
    torch::manual_seed(11);
    const torch::Tensor a = m->forward(x);
    torch::manual_seed(11);
    const torch::Tensor b = m->forward(x);
    torch::manual_seed(12);
    const torch::Tensor c = m->forward(x);
    EXPECT_TRUE(torch::equal(a, b));
    EXPECT_FALSE(torch::allclose(a, c));
  }
}

}  // namespace
}  // namespace liftkit::models
