// ONNX export against LibTorch through ONNX Runtime (npm's onnxruntime-node): every family
// of the family table and every single-switch ablation of it, with and without --tta, three
// sequence lengths and two batch sizes (window families: three batch sizes of R frames).
#include <gtest/gtest.h>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include <onnx/onnx_pb.h>

#include "core/error.h"
#include "data/h36m.h"
#include "eval/predict.h"
#include "export/onnx_export.h"
#include "export/ort_runner.h"
#include "models/model.h"

namespace liftkit::exporting {
namespace {

namespace fs = std::filesystem;

constexpr double kTolerance = 1e-4;  // metres, the bound

// A family's defaults at 16 channels, with `toggle` (a bool field) flipped when given.
std::optional<models::ModelConfig> variant(const std::string& family, const std::string& toggle) {
  models::ModelConfig cfg;
  cfg.options = models::default_options(family);
  cfg.joints = models::joint_layout(data::h36m17_skeleton());
  bool found = toggle.empty();
  models::for_each_field(cfg.options, [&](const char* key, auto& value, const char*, auto) {
    using T = std::decay_t<decltype(value)>;
    if constexpr (std::is_same_v<T, int64_t>) {
      if (std::string(key) == "channels") value = 16;
    } else if constexpr (std::is_same_v<T, double>) {
      if (std::string(key) == "dropout") value = 0.25;  // must vanish from the graph
    } else if constexpr (std::is_same_v<T, bool>) {
      if (toggle == key) {
        value = !value;
        found = true;
      }
    }
  });
  if (!found || models::find_config_problem(cfg)) return std::nullopt;
  return cfg;
}

// The default of each family, then each bool switch flipped alone (VideoPose3D causal,
// graph attention without IntrinA or Atten, GCN without A, IntrinA or Atten).
std::vector<std::pair<std::string, models::ModelConfig>> all_variants() {
  std::vector<std::pair<std::string, models::ModelConfig>> out;
  for (const std::string& family : models::model_families()) {
    out.emplace_back(family, *variant(family, ""));
    models::ModelConfig probe;
    probe.options = models::default_options(family);
    models::for_each_field(probe.options, [&](const char* key, auto& value, const char*, auto) {
      if constexpr (std::is_same_v<std::decay_t<decltype(value)>, bool>)
        if (auto v = variant(family, key)) out.emplace_back(fmt::format("{} {}={}", family, key, !value), *v);
    });
  }
  // GCN with only its first three graph convs modulated: the export must follow per block.
  models::ModelConfig partial = *variant("gcn_attention", "");
  partial.get<models::GcnAttentionOptions>().modulation_blocks = 3;
  out.emplace_back("gcn_attention modulation_blocks=3", partial);
  return out;
}

// Weights as after training: BN statistics and affine terms far from their defaults,
// IntrinA perturbed, so a skipped or misplaced term would show.
models::LiftingModel random_model(const models::ModelConfig& cfg, uint64_t seed) {
  torch::manual_seed(static_cast<int64_t>(seed));
  auto model = models::make_model(cfg, models::Variant::Dense);
  torch::NoGradGuard no_grad;
  for (auto& m : model->modules(/*include_self=*/false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm1dImpl>()) {
      bn->weight.uniform_(0.5, 1.5);
      bn->bias.normal_(0.0, 0.2);
      bn->running_mean.normal_(0.0, 0.2);
      bn->running_var.uniform_(0.5, 1.5);
    }
  }
  for (auto& p : model->named_parameters())
    if (p.key().find("intrinsic") != std::string::npos) p.value().add_(torch::randn_like(p.value()) * 0.5);
    else if (p.key().find("modulation") != std::string::npos) p.value().uniform_(0.5, 1.5);  // starts as ones
  model->eval();
  return model;
}

// What liftkit computes: the Dense forward, or eval's flip TTA per sequence.
torch::Tensor libtorch_output(models::LiftingModel& model, const torch::Tensor& x, bool tta) {
  torch::NoGradGuard no_grad;
  if (!tta) return model->forward(x);
  const auto& j = model->config().joints;
  const torch::Tensor perm =
      eval::mirror_permutation(static_cast<int>(j.num_joints_in), j.joints_left, j.joints_right, torch::kCPU);
  std::vector<torch::Tensor> out;
  for (int64_t b = 0; b < x.size(0); ++b) out.push_back(eval::predict_window(model, x[b], perm));
  return torch::stack(out);
}

class OnnxExport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { runner_ = new std::string(find_ort_runner("")); }
  static void TearDownTestSuite() { delete runner_; }

  // Exports `model`, runs every input through ONNX Runtime and returns the worst difference.
  double worst_difference(models::LiftingModel& model, const OnnxOptions& options,
                          const std::vector<torch::Tensor>& inputs, const std::string& label) {
    const OnnxModel m = export_onnx(model, options);
    for (const auto& op : m.op_types)
      EXPECT_NE(std::find(allowed_ops().begin(), allowed_ops().end(), op), allowed_ops().end())
          << label << ": operator " << op << " is not on the allow-list";
    core::TempDir dir("liftkit-onnx-test");
    const std::string path = (fs::path(dir.path()) / "model.onnx").string();
    write_onnx(m, path);
    const auto outputs = run_ort(*runner_, path, dir.path(), inputs, 1);
    double worst = 0;
    for (size_t i = 0; i < inputs.size(); ++i) {
      const torch::Tensor expected = libtorch_output(model, inputs[i], options.tta);
      EXPECT_EQ(outputs[i].sizes(), expected.sizes()) << label << " input " << inputs[i].sizes();
      if (outputs[i].sizes() != expected.sizes()) return 1e9;
      // A comparison of near-zero outputs would prove nothing.
      EXPECT_GT(expected.abs().max().item<double>(), 1e-2) << label;
      worst = std::max(worst, (outputs[i] - expected).abs().max().item<double>());
    }
    return worst;
  }

  static std::string* runner_;
};
std::string* OnnxExport::runner_ = nullptr;

TEST_F(OnnxExport, EveryFamilyOfTheTableHasAnExporter) {
  const auto exportable = exportable_families();
  for (const auto& family : models::model_families())
    EXPECT_NE(std::find(exportable.begin(), exportable.end(), family), exportable.end())
        << "family " << family << " cannot be exported to ONNX";
}

TEST_F(OnnxExport, EveryFamilyAndAblationMatchesLibTorchWithAndWithoutTta) {
  const auto variants = all_variants();
  ASSERT_GE(variants.size(), 9u);  // 3 families + causal + 2 + 3 ablations
  uint64_t seed = 1;
  for (const auto& [label, cfg] : variants) {
    auto model = random_model(cfg, seed++);
    const int64_t R = model->receptive_field(), J = cfg.joints.num_joints_in;
    std::vector<torch::Tensor> inputs;
    if (is_window_family(cfg.family())) {
      for (int64_t b : {1, 2, 5}) inputs.push_back(torch::randn({b, R, J, 2}) * 0.4);
    } else {
      for (int64_t b : {1, 3})
        for (int64_t t : {R, R + 7, R + 40}) inputs.push_back(torch::randn({b, t, J, 2}) * 0.4);
    }
    for (bool tta : {false, true}) {
      const double worst = worst_difference(model, OnnxOptions{13, tta}, inputs, label);
      std::cout << fmt::format("  {}{}: max |ORT - LibTorch| = {:.2e} m over {} inputs\n", label,
                               tta ? " --tta" : "", worst, inputs.size());
      EXPECT_LE(worst, kTolerance) << label << (tta ? " --tta" : "") << ": max |ORT - LibTorch| = " << worst << " m";
    }
  }
}

// A trajectory model beside the pose model: the second output root_3d equals LibTorch's
// trajectory over the pose model's window (cropped when its receptive field is narrower),
// with and without TTA, for a sequence family and a window family; positions_3d is unchanged.
TEST_F(OnnxExport, TrajectoryOutputMatchesLibTorch) {
  for (const std::string& family : {std::string("videopose3d"), std::string("graph_attention")}) {
    for (const std::vector<int64_t>& widths : {std::vector<int64_t>{3, 3, 3}, std::vector<int64_t>{3, 3}}) {
      const std::string label = fmt::format("{} + trajectory {}", family, fmt::join(widths, ","));
      auto pose = random_model(*variant(family, ""), 40 + widths.size());
      models::ModelConfig tcfg = *variant("videopose3d", "");
      tcfg.get<models::VideoPose3DOptions>().filter_widths = widths;
      tcfg.joints.num_joints_out = 1;
      auto traj = random_model(tcfg, 50 + widths.size());
      {  // the root's depth a few metres, as trained ones predict
        torch::NoGradGuard no_grad;
        traj->named_parameters()["shrink.bias"].copy_(torch::tensor({0.1f, -0.2f, 4.5f}));
      }
      const int64_t R = pose->receptive_field();
      std::vector<torch::Tensor> inputs;
      if (is_window_family(family)) {
        for (int64_t b : {1, 3}) inputs.push_back(torch::randn({b, R, 17, 2}) * 0.4);
      } else {
        for (int64_t t : {R, R + 9}) inputs.push_back(torch::randn({2, t, 17, 2}) * 0.4);
      }
      for (bool tta : {false, true}) {
        const OnnxModel m = export_onnx(pose, OnnxOptions{13, tta}, &traj);
        ASSERT_EQ(m.outputs.size(), 2u);
        EXPECT_EQ(m.outputs[1].name, kRootOutputName);
        bool described = false;
        for (const auto& [k, v] : m.metadata) described = described || (k == "liftkit.outputs" && v == "positions_3d,root_3d");
        EXPECT_TRUE(described) << label;
        core::TempDir dir("liftkit-onnx-traj");
        const std::string path = (fs::path(dir.path()) / "model.onnx").string();
        write_onnx(m, path);
        const auto roots = run_ort(*runner_, path, dir.path(), inputs, 1, kRootOutputName);
        const auto poses = run_ort(*runner_, path, dir.path(), inputs, 1);
        double worst = 0;
        for (size_t i = 0; i < inputs.size(); ++i) {
          torch::NoGradGuard no_grad;
          const auto x = inputs[i];
          const auto cropped = models::crop_window(x, pose->geometry(), traj->geometry());
          torch::Tensor expected;
          if (!tta) {
            expected = traj->forward(cropped);
          } else {
            const auto perm = eval::mirror_permutation(17, pose->config().joints.joints_left,
                                                       pose->config().joints.joints_right, torch::kCPU);
            std::vector<torch::Tensor> out;
            for (int64_t b = 0; b < x.size(0); ++b)
              out.push_back(eval::predict_window(traj, cropped[b], perm, torch::zeros({1}, torch::kInt64)));
            expected = torch::stack(out);
          }
          ASSERT_EQ(roots[i].sizes(), expected.sizes()) << label;
          ASSERT_EQ(poses[i].sizes(), libtorch_output(pose, x, tta).sizes()) << label;
          EXPECT_GT(expected.abs().max().item<double>(), 1.0) << label;
          worst = std::max(worst, (roots[i] - expected).abs().max().item<double>());
          worst = std::max(worst, (poses[i] - libtorch_output(pose, x, tta)).abs().max().item<double>());
        }
        std::cout << fmt::format("  {}{}: max |ORT - LibTorch| = {:.2e} m\n", label, tta ? " --tta" : "", worst);
        EXPECT_LE(worst, kTolerance) << label << (tta ? " --tta" : "");
      }
    }
  }
}

TEST_F(OnnxExport, EveryOpsetFrom13To17PassesTheCheckerAndRuns) {
  models::ModelConfig cfg = *variant("videopose3d", "");
  auto model = random_model(cfg, 3);
  const auto x = torch::randn({2, model->receptive_field() + 3, 17, 2}) * 0.4;
  for (int64_t opset = kMinOpset; opset <= kMaxOpset; ++opset) {
    const OnnxModel m = export_onnx(model, OnnxOptions{opset, false});
    onnx::ModelProto proto;
    ASSERT_TRUE(proto.ParseFromString(m.bytes));
    EXPECT_EQ(proto.opset_import(0).version(), opset);
  }
  EXPECT_LE(worst_difference(model, OnnxOptions{17, true}, {x}, "opset 17"), kTolerance);
}

TEST_F(OnnxExport, SequenceModelsDeclareDynamicBatchAndTimeWindowModelsOnlyBatch) {
  for (const std::string family : {"videopose3d", "graph_attention", "gcn_attention"}) {
    auto model = random_model(*variant(family, ""), 4);
    const OnnxModel m = export_onnx(model, OnnxOptions{});
    onnx::ModelProto proto;
    ASSERT_TRUE(proto.ParseFromString(m.bytes));
    const auto& in = proto.graph().input(0).type().tensor_type().shape();
    const auto& out = proto.graph().output(0).type().tensor_type().shape();
    ASSERT_EQ(in.dim_size(), 4);
    ASSERT_EQ(out.dim_size(), 4);
    EXPECT_EQ(proto.graph().input(0).name(), kInputName);
    EXPECT_EQ(proto.graph().output(0).name(), kOutputName);
    EXPECT_EQ(in.dim(0).dim_param(), "batch");
    EXPECT_EQ(in.dim(2).dim_value(), 17);
    EXPECT_EQ(out.dim(3).dim_value(), 3);
    if (family == "graph_attention") {
      EXPECT_TRUE(m.window);
      EXPECT_EQ(in.dim(1).dim_value(), model->receptive_field());
      EXPECT_EQ(out.dim(1).dim_value(), 1);
    } else {
      EXPECT_FALSE(m.window);
      EXPECT_EQ(in.dim(1).dim_param(), "frames");
      EXPECT_EQ(out.dim(1).dim_param(), "frames_out");
    }
    // No graph input besides the keypoints: weights are initializers.
    EXPECT_EQ(proto.graph().input_size(), 1);
  }
}

TEST_F(OnnxExport, MetadataRecordsFamilyGeometryJointsAndNormalisation) {
  models::ModelConfig cfg = *variant("videopose3d", "causal");
  auto model = random_model(cfg, 5);
  const OnnxModel m = export_onnx(model, OnnxOptions{13, true});
  onnx::ModelProto proto;
  ASSERT_TRUE(proto.ParseFromString(m.bytes));
  std::map<std::string, std::string> meta;
  for (const auto& p : proto.metadata_props()) meta[p.key()] = p.value();
  EXPECT_EQ(meta["liftkit.family"], "videopose3d");
  EXPECT_EQ(meta["liftkit.receptive_field"], "27");
  EXPECT_EQ(meta["liftkit.causal_shift"], "13");
  EXPECT_EQ(meta["liftkit.pad"], "13");
  EXPECT_EQ(meta["liftkit.joints_in"], "17");
  EXPECT_EQ(meta["liftkit.parents"], "[-1,0,1,2,0,4,5,0,7,8,9,8,11,12,8,14,15]");
  EXPECT_EQ(meta["liftkit.tta"], "true");
  EXPECT_NE(meta["liftkit.input_normalisation"].find("2u/w - 1"), std::string::npos);
  EXPECT_NE(meta["liftkit.config"].find("causal=true"), std::string::npos) << meta["liftkit.config"];
}

TEST_F(OnnxExport, RefusesWhatItCannotExportAndSaysWhy) {
  auto model = random_model(*variant("videopose3d", ""), 6);
  EXPECT_THROW(export_onnx(model, OnnxOptions{12, false}), UsageError);
  EXPECT_THROW(export_onnx(model, OnnxOptions{18, false}), UsageError);
  {
    torch::NoGradGuard no_grad;
    model->named_parameters()["layers_conv.1.weight"][0][0][0] = std::nanf("");
  }
  try {
    export_onnx(model, OnnxOptions{});
    ADD_FAILURE() << "NaN weights were exported";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("layers_conv.1.weight"), std::string::npos) << e.what();
  }
  models::ModelConfig odd = *variant("videopose3d", "");
  odd.joints.num_joints_out = 16;
  auto mismatched = random_model(odd, 7);
  try {
    export_onnx(mismatched, OnnxOptions{13, true});
    ADD_FAILURE() << "--tta was accepted for 17 -> 16 joints";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--tta"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(export_onnx(mismatched, OnnxOptions{13, false}));
}

}  // namespace
}  // namespace liftkit::exporting
