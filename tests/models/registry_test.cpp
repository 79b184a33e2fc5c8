// The family table: known names, unknown-name errors, construction through make_model.
#include <gtest/gtest.h>

#include "core/error.h"
#include "models/model.h"
#include "models/temporal_model.h"
#include "tests/models/model_test_util.h"

namespace liftkit::models {
namespace {

TEST(Registry, ListsVideoPose3dFirst) {
  const auto names = model_families();
  ASSERT_FALSE(names.empty());
  EXPECT_EQ(names.front(), "videopose3d");
}

TEST(Registry, UnknownFamilyListsTheKnownOnes) {
  try {
    default_options("transformer9000");
    FAIL() << "expected UsageError";
  } catch (const UsageError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("transformer9000"), std::string::npos) << msg;
    for (const auto& name : model_families()) EXPECT_NE(msg.find(name), std::string::npos) << msg;
  }
}

TEST(Registry, EveryFamilyHasDefaultsThatBuild) {
  const std::vector<std::string> expected{"videopose3d", "graph_attention", "gcn_attention"};
  EXPECT_EQ(model_families(), expected);
  for (const auto& name : model_families()) {
    ModelConfig cfg;
    cfg.options = default_options(name);
    EXPECT_STREQ(cfg.family(), name.c_str());
    EXPECT_FALSE(find_options_problem(cfg.options).has_value()) << name;
  }
}

TEST(Registry, BuildsTheRequestedVariant) {
  const ModelConfig cfg = test::small_config();
  auto dense = make_model(cfg, Variant::Dense);
  auto strided = make_model(cfg, Variant::Training);
  EXPECT_NE(dense->as<TemporalModelImpl>(), nullptr);
  EXPECT_NE(strided->as<TemporalModelOptimized1fImpl>(), nullptr);
  EXPECT_EQ(dense->config().get<models::VideoPose3DOptions>().channels, cfg.get<models::VideoPose3DOptions>().channels);
  EXPECT_EQ(strided->receptive_field(), 27);
}

TEST(Device, ParsesTheDeviceOption) {
  EXPECT_EQ(parse_device("cpu"), torch::Device(torch::kCPU));
  EXPECT_THROW(parse_device("tpu"), UsageError);
  EXPECT_THROW(parse_device(""), UsageError);
  if (torch::cuda::is_available()) {
    EXPECT_EQ(parse_device("cuda:0"), torch::Device(torch::kCUDA, 0));
    EXPECT_THROW(parse_device("cuda:x"), UsageError);
  } else {
    EXPECT_THROW(parse_device("cuda"), UsageError);  // this build/machine has no CUDA
  }
}

}  // namespace
}  // namespace liftkit::models
