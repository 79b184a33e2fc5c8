// evaluate() end to end: hand-built models with known outputs (TTA averaging, flip
// equivariance), windowed == single pass, checkpoints, and saved predictions read back.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <array>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <random>
#include <sstream>

#include <fmt/format.h>

#include "core/error.h"
#include "data/h36m.h"
#include "data/synth.h"
#include "eval/evaluate.h"
#include "eval/predict.h"
#include "tests/common/test_support.h"

namespace liftkit::eval {
namespace {

constexpr int kJ = 5;  // joint 0 on the midline, 1/3 and 2/4 mirror partners
const std::vector<int> kLeft{1, 2}, kRight{3, 4};

// out = (m_x, m_y, 0.1 |m|^2) * gain, m the mean 2D position over the R-frame window:
// exactly flip-equivariant, and its output at t depends on inputs t .. t + R - 1.
class WindowMeanImpl : public models::LiftingModelImpl {
 public:
  WindowMeanImpl(int64_t R, int64_t J) : R_(R) {
    cfg_.get<models::VideoPose3DOptions>().filter_widths = {R};
    cfg_.joints.num_joints_in = cfg_.joints.num_joints_out = J;
    gain_ = register_parameter("gain", torch::ones({1}));
  }
  torch::Tensor forward(torch::Tensor x) override {  // [B, T, J, 2] -> [B, T - R + 1, J, 3]
    const int64_t B = x.size(0), T = x.size(1), J = x.size(2);
    const auto c = x.permute({0, 2, 3, 1}).reshape({B, J * 2, T});
    const auto m = torch::avg_pool1d(c, R_, 1).reshape({B, J, 2, T - R_ + 1}).permute({0, 3, 1, 2});
    return torch::cat({m, 0.1 * m.square().sum(-1, true)}, -1) * gain_;
  }
  models::TemporalGeometry geometry() const override { return {(R_ - 1) / 2, (R_ - 1) / 2}; }
  void set_bn_momentum(double) override {}
  const models::ModelConfig& config() const override { return cfg_; }

 private:
  int64_t R_;
  models::ModelConfig cfg_;
  torch::Tensor gain_;
};

// out_j = c_j + (k x_j, 0, 0), R = 1: the constant part is not mirror-symmetric, so TTA
// changes it to ((c_j.x - c_p(j).x) / 2, (c_j.y + c_p(j).y) / 2, (c_j.z + c_p(j).z) / 2).
class LopsidedImpl : public models::LiftingModelImpl {
 public:
  static constexpr double kGain = 0.5;
  explicit LopsidedImpl(int64_t J) {
    cfg_.get<models::VideoPose3DOptions>().filter_widths = {1};
    cfg_.joints.num_joints_in = cfg_.joints.num_joints_out = J;
    c_ = register_parameter("c", torch::arange(J * 3, torch::kFloat32).view({J, 3}) * 0.01 +
                                     torch::tensor({0.3f, -0.2f, 0.1f}));
  }
  torch::Tensor forward(torch::Tensor x) override {
    const auto lift = torch::cat({x.narrow(-1, 0, 1) * kGain, torch::zeros_like(x)}, -1);
    return c_ + lift;  // [B, T, J, 3]
  }
  models::TemporalGeometry geometry() const override { return {0, 0}; }
  void set_bn_momentum(double) override {}
  const models::ModelConfig& config() const override { return cfg_; }
  torch::Tensor constants() const { return c_; }

 private:
  models::ModelConfig cfg_;
  torch::Tensor c_;
};

// A holder for a test model (ModuleHolder's forwarding constructor would take the derived
// shared_ptr as constructor arguments).
template <class Impl, class... Args>
models::LiftingModel holder(Args... args) {
  return models::LiftingModel(std::shared_ptr<models::LiftingModelImpl>(std::make_shared<Impl>(args...)));
}

struct SeqSpec {
  std::string action, camera;
  int64_t frames;
};

// Random inputs in [-1, 1] and random root-relative targets, packed like prepare_sequences.
data::SequenceSet make_set(const std::vector<SeqSpec>& specs, uint64_t seed) {
  data::SequenceSet set;
  set.num_joints = kJ;
  set.joints_left = kLeft;
  set.joints_right = kRight;
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  int64_t offset = 0;
  for (const auto& s : specs) {
    set.sequences.push_back({"S9", s.action, s.camera, offset, s.frames});
    offset += s.frames;
    for (int64_t i = 0; i < s.frames * kJ * 2; ++i) set.inputs_2d.push_back(u(rng));
    for (int64_t f = 0; f < s.frames; ++f)
      for (int j = 0; j < kJ; ++j)
        for (int c = 0; c < 3; ++c) set.targets_3d.push_back(j == 0 ? 0.0f : 0.3f * u(rng));
    for (int64_t f = 0; f < s.frames * 3; ++f) set.root_3d.push_back(0.0f);
  }
  return set;
}

torch::Tensor as_tensor(const data::FloatArray& a) {
  return torch::from_blob(const_cast<float*>(a.data()), a.shape, torch::kFloat32).clone();
}

void expect_same_report(const EvalReport& a, const EvalReport& b, double rel) {
  ASSERT_EQ(a.groups.size(), b.groups.size());
  for (const auto& [name, ga] : a.groups) {
    const auto& gb = b.groups.at(name);
    EXPECT_EQ(ga.frames, gb.frames) << name;
    EXPECT_EQ(ga.velocity_frames, gb.velocity_frames) << name;
    EXPECT_NEAR(ga.mpjpe_mm, gb.mpjpe_mm, rel * (1 + ga.mpjpe_mm)) << name;
    EXPECT_NEAR(ga.p_mpjpe_mm, gb.p_mpjpe_mm, rel * (1 + ga.p_mpjpe_mm)) << name;
    EXPECT_NEAR(ga.n_mpjpe_mm, gb.n_mpjpe_mm, rel * (1 + ga.n_mpjpe_mm)) << name;
    EXPECT_NEAR(ga.mpjve_mm, gb.mpjve_mm, rel * (1 + ga.mpjve_mm)) << name;
  }
}

TEST(Predict, MirrorSwapsPartnersAndNegatesX) {
  const auto perm = mirror_permutation(kJ, kLeft, kRight, torch::kCPU);
  EXPECT_TRUE(torch::equal(perm, torch::tensor({0, 3, 4, 1, 2}, torch::kInt64)));
  const auto p = torch::arange(kJ * 3, torch::kFloat32).view({1, kJ, 3});
  const auto m = mirror_poses(p, perm);
  EXPECT_EQ(m[0][1][0].item<float>(), -p[0][3][0].item<float>());
  EXPECT_EQ(m[0][1][1].item<float>(), p[0][3][1].item<float>());
  EXPECT_TRUE(torch::equal(mirror_poses(m, perm), p));
  EXPECT_THROW(mirror_permutation(kJ, {1}, {7}, torch::kCPU), Error);
}

TEST(Evaluate, KnownErrorsPerGroupThroughTheWholePipeline) {
  // R = 1 window mean: pred = (x, y, 0.1 |x|^2). Targets = pred + a known offset.
  auto model = holder<WindowMeanImpl>(1, kJ);
  auto set = make_set({{"Walking 1", "a", 10}, {"Walking", "a", 30}, {"Eating", "b", 7}}, 1);
  const std::vector<std::array<float, 3>> offsets{{0.010f, 0, 0}, {0, 0.020f, 0}, {0, 0, 0}};
  for (size_t s = 0; s < set.sequences.size(); ++s) {
    const auto& seq = set.sequences[s];
    for (int64_t f = seq.offset; f < seq.offset + seq.frames; ++f)
      for (int j = 0; j < kJ; ++j) {
        const float x = set.inputs_2d[(f * kJ + j) * 2], y = set.inputs_2d[(f * kJ + j) * 2 + 1];
        float* t = &set.targets_3d[(f * kJ + j) * 3];
        t[0] = x + offsets[s][0];
        t[1] = y + offsets[s][1];
        t[2] = 0.1f * (x * x + y * y) + offsets[s][2];
      }
  }
  EvalOptions options;
  options.tta = false;
  const auto report = evaluate(model, set, options);
  EXPECT_EQ(report.model_name, "videopose3d-1f");  // the family its config names
  EXPECT_EQ(report.parameters, 1);
  EXPECT_EQ(report.groups.at("Walking").frames, 40);
  EXPECT_NEAR(report.group_errors("Walking").mpjpe_mm, 17.5, 1e-3);
  EXPECT_NEAR(report.group_errors("Walking").mpjve_mm, 0.0, 1e-3);
  EXPECT_NEAR(report.group_errors("Walking").p_mpjpe_mm, 0.0, 1e-3);
  EXPECT_NEAR(report.group_errors("Eating").mpjpe_mm, 0.0, 1e-3);
  EXPECT_NEAR(report.average().mpjpe_mm, 17.5 / 2, 1e-3);
  // The model is flip-equivariant: TTA changes nothing.
  options.tta = true;
  expect_same_report(evaluate(model, set, options), report, 1e-6);
}

TEST(Evaluate, TtaAveragesThePredictionWithTheUnmirroredMirrorPrediction) {
  auto impl = std::make_shared<LopsidedImpl>(kJ);
  models::LiftingModel model{std::shared_ptr<models::LiftingModelImpl>(impl)};
  const auto set = make_set({{"Posing", "a", 12}, {"Posing", "b", 12}}, 2);
  EvalOptions options;
  std::vector<data::PredictionRecord> with_tta, without_tta;
  evaluate(model, set, options, &with_tta);
  options.tta = false;
  evaluate(model, set, options, &without_tta);
  ASSERT_EQ(with_tta.size(), 1u);
  ASSERT_EQ(with_tta[0].cameras, (std::vector<std::string>{"a", "b"}));
  ASSERT_EQ(with_tta[0].predictions_3d.shape, (std::vector<int64_t>{2, 12, kJ, 3}));

  const auto c = impl->constants().detach();
  const int partner[kJ] = {0, 3, 4, 1, 2};
  const auto inputs = torch::from_blob(const_cast<float*>(set.inputs_2d.data()), {2, 12, kJ, 2});
  auto expected_tta = torch::zeros({2, 12, kJ, 3});
  auto expected_plain = torch::zeros({2, 12, kJ, 3});
  for (int64_t cam = 0; cam < 2; ++cam)
    for (int64_t t = 0; t < 12; ++t)
      for (int j = 0; j < kJ; ++j) {
        const float x = inputs[cam][t][j][0].item<float>();
        const int p = partner[j];
        const float lift = static_cast<float>(LopsidedImpl::kGain) * x;
        expected_plain[cam][t][j] = c[j] + torch::tensor({lift, 0.0f, 0.0f});
        expected_tta[cam][t][j][0] = (c[j][0] - c[p][0]) / 2 + lift;
        expected_tta[cam][t][j][1] = (c[j][1] + c[p][1]) / 2;
        expected_tta[cam][t][j][2] = (c[j][2] + c[p][2]) / 2;
      }
  EXPECT_TRUE(torch::allclose(as_tensor(with_tta[0].predictions_3d), expected_tta, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(as_tensor(without_tta[0].predictions_3d), expected_plain, 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(expected_tta, expected_plain, 1e-3, 1e-3));
  EXPECT_TRUE(torch::equal(as_tensor(with_tta[0].targets_3d),
                           torch::from_blob(const_cast<float*>(set.targets_3d.data()), {2, 12, kJ, 3})));
}

TEST(Evaluate, WindowedEqualsSinglePass) {
  auto model = holder<WindowMeanImpl>(9, kJ);
  // A long sequence, one shorter than the receptive field, one exactly a window long.
  const auto set = make_set({{"Walking", "a", 3000}, {"Sitting 1", "a", 5}, {"Sitting 2", "b", 64}}, 3);
  EvalOptions single, windowed;
  single.window_frames = 1 << 20;
  windowed.window_frames = 64;
  std::vector<data::PredictionRecord> a, b, c;
  const auto r_single = evaluate(model, set, single, &a);
  const auto r_windowed = evaluate(model, set, windowed, &b);
  EXPECT_EQ(r_single.groups.at("Walking").velocity_frames, 2999);
  expect_same_report(r_single, r_windowed, 1e-9);
  windowed.window_frames = 7;
  expect_same_report(r_single, evaluate(model, set, windowed, &c), 1e-9);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].predictions_3d.values, b[i].predictions_3d.values) << a[i].action;
    EXPECT_EQ(a[i].predictions_3d.values, c[i].predictions_3d.values) << a[i].action;
  }
}

TEST(Evaluate, WindowedEqualsSinglePassForTheDenseVideoPose3D) {
  for (const bool causal : {false, true}) {
    models::ModelConfig cfg;
    cfg.get<models::VideoPose3DOptions>().filter_widths = {3, 3, 3};
    cfg.get<models::VideoPose3DOptions>().channels = 16;
    cfg.get<models::VideoPose3DOptions>().causal = causal;
    cfg.joints.num_joints_in = cfg.joints.num_joints_out = kJ;
    torch::manual_seed(11);
    auto model = models::make_model(cfg, models::Variant::Dense);
    const auto set = make_set({{"Greeting 1", "a", 1500}, {"Greeting", "b", 20}}, 4);
    EvalOptions single, windowed;
    single.window_frames = 1 << 20;
    windowed.window_frames = 50;
    std::vector<data::PredictionRecord> a, b;
    const auto r1 = evaluate(model, set, single, &a);
    const auto r2 = evaluate(model, set, windowed, &b);
    EXPECT_EQ(r1.receptive_field, 27);
    EXPECT_EQ(r1.model_name, "videopose3d-27f");
    expect_same_report(r1, r2, 1e-6);
    ASSERT_EQ(a.size(), 2u);
    ASSERT_EQ(b.size(), 2u);
    for (size_t i = 0; i < a.size(); ++i)
      EXPECT_TRUE(torch::allclose(as_tensor(a[i].predictions_3d), as_tensor(b[i].predictions_3d),
                                  1e-5, 1e-6))
          << "causal " << causal << ", " << a[i].action;
  }
}

TEST(Evaluate, RestoresTrainingModeAndChecksJoints) {
  auto model = holder<WindowMeanImpl>(3, kJ);
  model->train();
  const auto set = make_set({{"Waiting", "a", 9}}, 5);
  evaluate(model, set, EvalOptions{});
  EXPECT_TRUE(model->is_training());

  auto wrong = holder<WindowMeanImpl>(3, kJ + 1);
  EXPECT_THROW(evaluate(wrong, set, EvalOptions{}), Error);
  auto no_3d = set;
  no_3d.targets_3d.clear();
  EXPECT_THROW(evaluate(model, no_3d, EvalOptions{}), Error);
  EvalOptions bad;
  bad.window_frames = 0;
  EXPECT_THROW(evaluate(model, set, bad), UsageError);
}

// Reads an HDF5 predictions file with h5py and prints one line per action:
// "<subject>/<action>|<pred shape>|<target shape>|<cameras>|<max |target root|>",
// then "MPJPE_MM <value>" recomputed from the file alone.
const char* kDumpPredictions = R"PY(import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
out = open(sys.argv[2], "w")
errors = []
for s in f["subjects"]:
    for a in f["subjects"][s]["actions"]:
        g = f["subjects"][s]["actions"][a]
        p, t = g["predictions_3d"][()], g["targets_3d"][()]
        cams = g.attrs["cameras"] if "cameras" in g.attrs else g["predictions_3d"].attrs["cameras"]
        cams = [c.decode() if isinstance(c, bytes) else str(c) for c in cams]
        out.write("%s/%s|%s|%s|%s|%g\n" % (s, a, list(p.shape), list(t.shape), ",".join(cams),
                                           np.abs(t[:, :, 0]).max()))
        errors.append(np.linalg.norm(p.astype(np.float64) - t, axis=-1).mean(axis=-1).ravel())
out.write("MPJPE_MM %.6f\n" % (np.concatenate(errors).mean() * 1000))
)PY";

TEST(Evaluate, CheckpointAndSavedPredictionsOnSyntheticData) {
  data::SynthOptions synth;
  synth.subjects = {"S9"};
  synth.frames = 60;
  const auto dataset = data::synthesize(synth);

  models::ModelConfig cfg;
  cfg.get<models::VideoPose3DOptions>().filter_widths = {3, 3};
  cfg.get<models::VideoPose3DOptions>().channels = 16;
  torch::manual_seed(12);
  auto model = models::make_model(cfg, models::Variant::Dense);

  const liftkit::testing::ScopedTempDir tmp("eval_checkpoint");
  const std::filesystem::path dir = tmp.path();
  const auto checkpoint = (dir / "model.pt").string();
  {
    torch::serialize::OutputArchive archive;
    models::write_model(archive, model);
    archive.write("trainer/epoch", torch::tensor(7));  // training state is ignored
    archive.save_to(checkpoint);
  }

  EvalOptions options;
  options.subjects = {"S9"};
  const auto in_memory = evaluate(model, dataset, options, "synthetic");
  options.save_predictions = (dir / "predictions.h5").string();
  const auto from_checkpoint = evaluate_checkpoint(checkpoint, dataset, options, "synthetic");
  expect_same_report(in_memory, from_checkpoint, 1e-9);
  EXPECT_EQ(from_checkpoint.parameters, models::count_parameters(*model));

  // Every action of S9, every camera, every frame, grouped by action type.
  int64_t frames = 0;
  std::set<std::string> groups;
  std::map<std::string, std::string> expected_lines;
  for (const auto& [name, action] : dataset.subjects.at("S9").actions) {
    const int64_t C = action.keypoints_2d.dim(0), T = action.num_frames();
    frames += C * T;
    groups.insert(data::action_group(name));
    std::string cams;
    for (const auto& c : action.cameras) cams += (cams.empty() ? "" : ",") + c;
    expected_lines["S9/" + name] = fmt::format("[{}, {}, 17, 3]|[{}, {}, 17, 3]|{}", C, T, C, T, cams);
  }
  EXPECT_EQ(from_checkpoint.total_frames(), frames);
  std::set<std::string> got_groups;
  for (const auto& [g, sums] : from_checkpoint.groups) got_groups.insert(g);
  EXPECT_EQ(got_groups, groups);

  const auto script = (dir / "dump.py").string();
  const auto dump = (dir / "dump.txt").string();
  std::ofstream(script) << kDumpPredictions;
  const std::string command =
      LIFTKIT_PYTHON " " + script + " " + options.save_predictions + " " + dump;
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  std::ifstream in(dump);
  std::map<std::string, std::string> got_lines;
  double recomputed_mpjpe_mm = -1;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("MPJPE_MM ", 0) == 0) {
      recomputed_mpjpe_mm = std::stod(line.substr(9));
      continue;
    }
    const auto bar = line.find('|');
    const auto last = line.rfind('|');
    got_lines[line.substr(0, bar)] = line.substr(bar + 1, last - bar - 1);
    EXPECT_LT(std::stod(line.substr(last + 1)), 1e-6) << "targets are root-relative: " << line;
  }
  EXPECT_EQ(got_lines, expected_lines);
  // Anyone can recompute the metric from the file: pooled MPJPE over every frame.
  EXPECT_NEAR(recomputed_mpjpe_mm, from_checkpoint.frame_weighted().mpjpe_mm, 1e-3);
}

TEST(Evaluate, UnreadableCheckpointNamesTheFile) {
  const liftkit::testing::ScopedTempDir tmp("eval_not_a_checkpoint");
  const std::string path = tmp.file("not_a_checkpoint.pt");
  std::ofstream(path) << "not a torch archive";
  try {
    load_dense_model(path, torch::kCPU);
    FAIL() << "expected liftkit::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace liftkit::eval
