// What the trajectory model and semi-supervision must achieve, trained here on synthetic
// data (about a minute; its own ctest entry, semi_supervised_learning):
// - a trajectory model predicts the root clearly better than the mean training root (its
//   starting point, so this proves that it learned, not where it started);
// - with 10% of S1 labelled, adding S5..S8 unlabelled (VideoPose3D's protocol, shortened)
//   lowers the validation MPJPE of the same model after the same steps.
#include <gtest/gtest.h>

#include <algorithm>
#include <sstream>

#include "data/synth.h"
#include "test_util.h"
#include "train/semi_supervised.h"
#include "train/step.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

using testing::TempDir;

using testing::quiet;

double mean_of_last(const std::vector<EpochMetrics>& history, size_t n, double EpochMetrics::*field) {
  double sum = 0;
  for (size_t i = history.size() - n; i < history.size(); ++i) sum += history[i].*field;
  return sum / static_cast<double>(n);
}

TEST(SemiSupervisedLearning, TrajectoryModelBeatsTheMeanTrainingRoot) {
  data::SynthOptions synth;
  synth.subjects = {"S1", "S5", "S6", "S7", "S8", "S9"};
  synth.frames = 60;
  synth.seed = 4;
  const data::Dataset ds = data::synthesize(synth);
  RunConfig c;
  c.model.get<models::VideoPose3DOptions>().channels = 64;
  // Five subjects, as Human3.6M's protocol: with one, a test subject of another size looks
  // nearer or farther than it is (depth from 2D scale), which no amount of training fixes.
  c.data.subjects_train = {"S1", "S5", "S6", "S7", "S8"};
  c.data.subjects_test = {"S9"};
  c.train.epochs = 4;
  c.train.batch_size = 256;
  c.train.bn_momentum_end = 0.01;
  c.train.trajectory = true;
  TempDir dir("trajectory_learns");
  std::ostringstream log;
  const TrainResult r = train(c, ds, "synthetic", quiet(dir.str()), log);
  ASSERT_EQ(r.history.size(), 4u);

  const data::SequenceSet train_set = data::prepare_sequences(ds, split_options(c, false), "synthetic");
  const data::SequenceSet test_set = data::prepare_sequences(ds, split_options(c, true), "synthetic");
  const double baseline = mean_root_error_mm(test_set, mean_root(train_set, c.train.augment_flip));
  const double learned = r.history.back().val_trajectory_mm;
  std::cout << "  root error on S9: mean training root " << baseline << " mm, trajectory model " << learned
            << " mm after 4 epochs\n";
  EXPECT_GT(baseline, 300.0);  // the task is not trivial: roots move metres around the capture area
  EXPECT_LT(learned, 0.5 * baseline);
  EXPECT_NE(log.str().find("the mean training root scores"), std::string::npos);
}

TEST(SemiSupervisedLearning, UnlabelledSubjectsHelpWhenLabelsAreScarce) {
  data::SynthOptions synth;
  synth.subjects = {"S1", "S5", "S6", "S7", "S8", "S9"};
  synth.frames = 400;
  synth.seed = 2;
  const data::Dataset ds = data::synthesize(synth);
  RunConfig c;
  c.model.get<models::VideoPose3DOptions>().channels = 32;
  c.data.subjects_train = {"S1"};
  c.data.subjects_test = {"S9"};
  c.data.subset = 0.1;  // 10% of S1, as VideoPose3D's protocol
  c.train.epochs = 20;
  c.train.batch_size = 64;
  c.train.lr_decay = 0.98;
  c.train.bn_momentum_end = 0.01;
  c.train.warmup = 3;
  c.train.trajectory = true;  // both runs train the same two networks
  c.train.seed = 1;
  TempDir a("supervised"), b("semi");
  std::ostringstream log;
  const TrainResult supervised = train(c, ds, "synthetic", quiet(a.str()), log);
  RunConfig semi = c;
  semi.data.subjects_unlabeled = {"S5", "S6", "S7", "S8"};
  const TrainResult with_unlabelled = train(semi, ds, "synthetic", quiet(b.str()), log);
  ASSERT_EQ(supervised.history.size(), 20u);
  ASSERT_EQ(with_unlabelled.history.size(), 20u);
  // The same steps: the labelled sampler sets the epoch.
  EXPECT_EQ(supervised.history.back().epoch, with_unlabelled.history.back().epoch);
  // Over the last 5 epochs (single epochs of so small a validation set move by a few mm).
  const double sup = mean_of_last(supervised.history, 5, &EpochMetrics::val_mpjpe_mm);
  const double ssl = mean_of_last(with_unlabelled.history, 5, &EpochMetrics::val_mpjpe_mm);
  std::cout << "  validation MPJPE, mean of epochs 16-20: supervised " << sup << " mm, + S5..S8 unlabelled "
            << ssl << " mm\n";
  EXPECT_LT(ssl, sup);
  // The unlabelled terms were trained (and fell) after the warm-up only.
  EXPECT_TRUE(std::isnan(with_unlabelled.history[2].train_projection));
  EXPECT_LT(with_unlabelled.history.back().train_projection, with_unlabelled.history[3].train_projection);
  EXPECT_TRUE(std::isnan(supervised.history.back().train_projection));
}

}  // namespace
}  // namespace liftkit::train
