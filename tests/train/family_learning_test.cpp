// Every family learns: a short run of the real trainer on synthetic data (one subject to
// train, another to validate) must end well below the error of predicting the mean training
// pose, and within a stated factor of VideoPose3D's error after the same steps. A family
// whose joint features collapse or never differ (GCNAttention before joint_norm and
// self_term) fails. Its own ctest entry (train_learning): under two minutes.
#include <gtest/gtest.h>

#include <map>
#include <sstream>

#include "data/sampler.h"
#include "models/options.h"
#include "test_util.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

using testing::TempDir;

const data::Dataset& learning_dataset() {
  static const data::Dataset ds = [] {
    data::SynthOptions o;
    o.subjects = {"S1", "S9"};
    o.frames = 60;  // 30 actions x 4 cameras x 60 frames: 7,200 frames per subject
    o.seed = 11;
    return data::synthesize(o);
  }();
  return ds;
}

// The same recipe for every family: the published one, shortened (3 epochs of 225 steps).
RunConfig learning_config(const std::string& family) {
  RunConfig c;
  c.model.options = models::default_options(family);
  // Narrow enough for seconds per epoch (GCNAttention: 128 channels is its widest blocks'
  // width, 16 to 64 before); graph attention keeps its published widths.
  std::visit([](auto& o) { o.channels = 128; }, c.model.options);
  c.data.subjects_train = {"S1"};
  c.data.subjects_test = {"S9"};
  c.train.epochs = 3;
  c.train.batch_size = 64;  // 225 Adam steps per epoch
  c.train.bn_momentum_end = 0.01;  // as configs/smoke.toml: 0.001 freezes BN too early
  c.train.checkpoint_every = 0;
  c.train.seed = 5;
  return c;
}

// Validation MPJPE (mm) after the last epoch of learning_config(family).
double trained_val_mm(const RunConfig& config) {
  static std::map<std::string, double> cache;  // VideoPose3D's run serves every family
  std::ostringstream key;
  key << config.model.family() << "/" << config.train.epochs;
  if (auto it = cache.find(key.str()); it != cache.end()) return it->second;
  TempDir dir(std::string("learning_") + config.model.family());
  TrainOptions o;
  o.run_dir = dir.str();
  o.progress = ProgressBar::Mode::Off;
  std::ostringstream log;
  const TrainResult r = train(config, learning_dataset(), "synthetic data", o, log);
  EXPECT_EQ(static_cast<int64_t>(r.history.size()), config.train.epochs) << log.str();
  const double mm = r.history.back().val_mpjpe_mm;
  std::cout << config.model.family() << ": " << log.str();
  return cache[key.str()] = mm;
}

// The error (mm) of predicting the mean S1 pose for every S9 frame.
double mean_pose_val_mm() {
  data::SplitOptions train_split, test_split;
  train_split.subjects = {"S1"};
  test_split.subjects = {"S9"};
  const data::SequenceSet tr = data::prepare_sequences(learning_dataset(), train_split, "train");
  const data::SequenceSet te = data::prepare_sequences(learning_dataset(), test_split, "test");
  const int64_t J = tr.num_joints;
  const torch::Tensor y_tr = torch::from_blob(const_cast<float*>(tr.targets_3d.data()), {tr.total_frames(), J, 3});
  const torch::Tensor y_te = torch::from_blob(const_cast<float*>(te.targets_3d.data()), {te.total_frames(), J, 3});
  const torch::Tensor mean = y_tr.to(torch::kDouble).mean(0, /*keepdim=*/true);
  return 1000 * (y_te.to(torch::kDouble) - mean).norm(2, -1).mean().item<double>();
}

class FamilyLearning : public ::testing::TestWithParam<std::string> {};

INSTANTIATE_TEST_SUITE_P(EveryFamily, FamilyLearning, ::testing::ValuesIn(models::model_families()),
                         [](const auto& info) { return info.param; });

// Well below the mean pose: at most 0.6 of its error; within 1.5x of VideoPose3D's error after
// the same 3 epochs. Measured by this test (2 threads): VideoPose3D 77 mm, graph attention
// 77 mm, GCNAttention 96 mm (1.24x), the mean pose 184 mm. GCNAttention as issue 16 found it
// ended above the mean pose (608 mm); with joint_norm and self_term only (dropout on blocks
// 4-7, no modulation, raw attention scores) it ended at 157 mm at 64 channels, 2.0x.
TEST_P(FamilyLearning, EndsWellBelowTheMeanPoseAndNearVideoPose3D) {
  const double mean_mm = mean_pose_val_mm();
  const double vp3d_mm = trained_val_mm(learning_config("videopose3d"));
  const double mm = trained_val_mm(learning_config(GetParam()));
  std::cout << GetParam() << ": validation " << mm << " mm; VideoPose3D " << vp3d_mm << " mm; mean pose "
            << mean_mm << " mm\n";
  EXPECT_GT(mean_mm, 100.0) << "the mean pose should be a poor predictor of synthetic motion";
  EXPECT_LT(mm, 0.6 * mean_mm) << "not well below the mean pose's error";
  EXPECT_LT(mm, 1.5 * vp3d_mm) << "far behind VideoPose3D";
}

}  // namespace
}  // namespace liftkit::train
