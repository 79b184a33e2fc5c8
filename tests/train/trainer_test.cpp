// The training loop: the loss has known answers, weights copy exactly between variants, a
// tiny model overfits, and an interrupted + resumed run is bit-identical to one in one go.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "data/sampler.h"
#include "test_util.h"
#include "models/options.h"
#include "train/checkpoint.h"
#include "train/run_files.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

using testing::TempDir;

using testing::quiet;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

TEST(Trainer, MpjpeLossKnownAnswers) {
  auto target = torch::randn({2, 3, 17, 3});
  auto shifted = target.clone();
  shifted.select(3, 0) += 0.010;  // 10 mm along x, metres
  EXPECT_NEAR(mpjpe_loss(shifted, target).item<double>(), 0.010, 1e-6);
  auto diagonal = target + 0.003;  // (3, 3, 3) mm: |d| = 3 sqrt(3) mm
  EXPECT_NEAR(mpjpe_loss(diagonal, target).item<double>(), 0.003 * std::sqrt(3.0), 1e-6);
  EXPECT_DOUBLE_EQ(mpjpe_loss(target, target).item<double>(), 0.0);
  EXPECT_THROW(mpjpe_loss(target, target.slice(1, 0, 2)), c10::Error);
}

TEST(Trainer, CopiedWeightsGiveTheSameOutputsInBothVariants) {
  models::ModelConfig cfg;
  cfg.get<models::VideoPose3DOptions>().filter_widths = {3, 3};
  cfg.get<models::VideoPose3DOptions>().channels = 16;
  torch::manual_seed(1);
  auto training = models::make_model(cfg, models::Variant::Training);
  torch::manual_seed(2);
  auto dense = models::make_model(cfg, models::Variant::Dense);
  // Give the BatchNorm running statistics non-default values to copy.
  training->train();
  training->forward(torch::randn({64, 9, 17, 2}));
  copy_weights(training, dense);
  EXPECT_TRUE(testing::identical(*training, *dense));
  training->eval();
  dense->eval();
  torch::NoGradGuard no_grad;
  auto x = torch::randn({5, 9, 17, 2});
  EXPECT_TRUE(torch::allclose(training->forward(x), dense->forward(x), 1e-4, 1e-5));
}

// validation_mpjpe_mm is the dense model's per-epoch score; here it runs on the training set
// itself, so this checks that the dense copy follows the overfit, not generalisation.
TEST(Trainer, TinyModelOverfitsAndTheDenseScoreOnTheTrainingSetFollows) {
  const data::Dataset ds = testing::tiny_dataset(40);
  data::SplitOptions split;
  split.subjects = {"S1"};
  split.action_prefixes = {"Walking 1"};  // 4 cameras x 40 frames
  const data::SequenceSet set = data::prepare_sequences(ds, split, "tiny");

  models::ModelConfig cfg;
  cfg.get<models::VideoPose3DOptions>().filter_widths = {3};
  cfg.get<models::VideoPose3DOptions>().channels = 64;
  cfg.get<models::VideoPose3DOptions>().dropout = 0.0;
  torch::manual_seed(5);
  auto model = models::make_model(cfg, models::Variant::Training);
  auto dense = models::make_model(cfg, models::Variant::Dense);
  copy_weights(model, dense);
  const double before_mm = validation_mpjpe_mm(dense, set, torch::kCPU);

  data::ChunkOptions chunks;
  chunks.batch_size = 64;
  chunks.pad = model->pad();
  chunks.seed = 1;
  data::ChunkSampler sampler(set, chunks);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(3e-3).amsgrad(true));
  data::Batch batch;
  double first_mm = 0, last_epoch_mm = 0;
  for (int epoch = 0; epoch < 40; ++epoch) {
    model->train();
    sampler.start_epoch();
    double sum = 0;
    int64_t n = 0;
    while (sampler.next(batch)) {
      auto x = torch::from_blob(batch.inputs.data(), {batch.size, batch.input_frames, 17, 2});
      auto y = torch::from_blob(batch.targets.data(), {batch.size, 1, 17, 3});
      auto loss = mpjpe_loss(model->forward(x), y);
      model->zero_grad(true);
      loss.backward();
      optimizer.step();
      if (epoch == 0 && n == 0) first_mm = 1000 * loss.item<double>();
      sum += 1000 * loss.item<double>() * batch.size;
      n += batch.size;
    }
    last_epoch_mm = sum / n;
  }
  copy_weights(model, dense);
  const double after_mm = validation_mpjpe_mm(dense, set, torch::kCPU);
  EXPECT_LT(last_epoch_mm, 0.25 * first_mm) << "first step " << first_mm << " mm";
  EXPECT_LT(after_mm, 0.35 * before_mm) << "before " << before_mm << " mm";
}

TEST(Trainer, ResumeIsBitIdenticalToOneGo) {
  const data::Dataset ds = testing::tiny_dataset(40);
  const RunConfig cfg = testing::tiny_config();  // 2 epochs
  TempDir one("one_go"), split("split");

  std::ostringstream log_one, log_split;
  TrainResult whole = train(cfg, ds, "tiny", quiet(one.str()), log_one);
  ASSERT_EQ(whole.history.size(), 2u);

  TrainOptions first = quiet(split.str());
  first.stop_after_epochs = 1;
  TrainResult half = train(cfg, ds, "tiny", first, log_split);
  ASSERT_EQ(half.history.size(), 1u);
  // A second fresh start into the same directory would overwrite the run: refused.
  EXPECT_THROW(train(cfg, ds, "tiny", quiet(split.str()), log_split), UsageError);

  TrainOptions again = quiet(split.str());
  again.resume = true;
  const RunConfig saved = resume_config(split.str(), {});
  EXPECT_EQ(config_to_toml(saved), config_to_toml(cfg));
  TrainResult resumed = train(saved, ds, "tiny", again, log_split);
  ASSERT_EQ(resumed.history.size(), 2u);

  EXPECT_TRUE(testing::identical(*whole.model, *resumed.model));
  for (size_t e = 0; e < 2; ++e) {
    EXPECT_EQ(whole.history[e].train_mpjpe_mm, resumed.history[e].train_mpjpe_mm) << e;
    EXPECT_EQ(whole.history[e].val_mpjpe_mm, resumed.history[e].val_mpjpe_mm) << e;
    EXPECT_EQ(whole.history[e].lr, resumed.history[e].lr);
    EXPECT_EQ(whole.history[e].bn_momentum, resumed.history[e].bn_momentum);
  }
  EXPECT_EQ(whole.history[1].lr, cfg.train.lr * cfg.train.lr_decay);

  // The saved checkpoints agree too, and nothing temporary is left.
  CheckpointReader a(one.file("last.pt")), b(split.file("last.pt"));
  EXPECT_EQ(a.state().sampler_rng, b.state().sampler_rng);
  EXPECT_EQ(b.state().epochs_done, 2);
  for (const auto& name : split.files()) EXPECT_EQ(name.find(".tmp-"), std::string::npos) << name;
  EXPECT_EQ(split.files(), (std::vector<std::string>{"best.pt", "config.toml", "last.pt", "loss.svg",
                                                     "metrics.csv"}));
  const std::string csv = read_file(split.file("metrics.csv"));
  EXPECT_EQ(csv.rfind("epoch,train_mpjpe_mm,val_mpjpe_mm,lr,bn_momentum,seconds,samples_per_s\n1,", 0), 0u)
      << csv;
  EXPECT_NE(csv.find("\n2,"), std::string::npos) << csv;
  EXPECT_EQ(read_file(split.file("config.toml")), config_to_toml(cfg));

  // Negative control: the comparison above is sensitive. Resuming with another seed (other
  // dropout masks in epoch 2) must change the weights.
  TempDir other("other_seed");
  TrainOptions o1 = quiet(other.str());
  o1.stop_after_epochs = 1;
  train(cfg, ds, "tiny", o1, log_split);
  TrainOptions o2 = quiet(other.str());
  o2.resume = true;
  o2.allow_changes = true;  // a changed train.seed is refused otherwise (RefusesChangedInputs)
  TrainResult changed = train(resume_config(other.str(), {"train.seed=8"}), ds, "tiny", o2, log_split);
  EXPECT_FALSE(testing::identical(*whole.model, *changed.model));
}

TEST(Trainer, WritesEpochCheckpointsAndSummaries) {
  const data::Dataset ds = testing::tiny_dataset(40);
  RunConfig cfg = testing::tiny_config();
  cfg.train.epochs = 2;
  cfg.train.checkpoint_every = 1;
  cfg.model.get<models::VideoPose3DOptions>().channels = 8;
  TempDir dir("epochs");
  std::ostringstream log;
  train(cfg, ds, "tiny", quiet(dir.str()), log);
  EXPECT_EQ(dir.files(), (std::vector<std::string>{"best.pt", "config.toml", "epoch_001.pt", "epoch_002.pt",
                                                   "last.pt", "loss.svg", "metrics.csv"}));
  EXPECT_EQ(CheckpointReader(dir.file("epoch_001.pt")).state().epochs_done, 1);
  EXPECT_EQ(CheckpointReader(dir.file("epoch_002.pt")).state().epochs_done, 2);
  const std::string text = log.str();
  EXPECT_NE(text.find("epoch 1/2  train"), std::string::npos) << text;
  EXPECT_NE(text.find("epoch 2/2  train"), std::string::npos) << text;
  // A resume with a different model is refused, naming both.
  TrainOptions resume = quiet(dir.str());
  resume.resume = true;
  RunConfig wider = cfg;
  wider.model.get<models::VideoPose3DOptions>().channels = 16;
  wider.train.epochs = 3;
  try {
    train(wider, ds, "tiny", resume, log);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("differs from the config's"), std::string::npos) << e.what();
  }
}

// Issue 9 D4: a kill after last.pt and before best.pt / metrics.csv / loss.svg of the final
// epoch. The files that a crash leaves stale are recreated here from a finished run; the
// resume (which has nothing left to train) must repair them from last.pt.
TEST(Trainer, ResumeRepairsFilesStaleAfterACrash) {
  const data::Dataset ds = testing::tiny_dataset(40);
  RunConfig cfg = testing::tiny_config();
  cfg.train.checkpoint_every = 1;
  TempDir dir("repair");
  std::ostringstream log;
  TrainResult whole = train(cfg, ds, "tiny", quiet(dir.str()), log);
  ASSERT_EQ(whole.history.size(), 2u);
  const bool last_is_best = whole.history[1].val_mpjpe_mm < whole.history[0].val_mpjpe_mm;
  // The state a kill right after epoch 2's last.pt leaves: best.pt and the run files of epoch 1.
  // best.pt, last.pt and epoch_002.pt may be one inode (hard links): unlink before copying.
  std::filesystem::remove(dir.file("best.pt"));
  std::filesystem::copy_file(dir.file("epoch_001.pt"), dir.file("best.pt"));
  std::filesystem::remove(dir.file("epoch_002.pt"));
  write_run_files(dir.str(), {whole.history[0]});
  TrainOptions again = quiet(dir.str());
  again.resume = true;
  std::ostringstream resumed_log;
  train(cfg, ds, "tiny", again, resumed_log);
  EXPECT_NE(resumed_log.str().find("nothing to train"), std::string::npos) << resumed_log.str();
  EXPECT_EQ(read_file(dir.file("metrics.csv")), metrics_csv(whole.history));
  EXPECT_EQ(CheckpointReader(dir.file("epoch_002.pt")).state().epochs_done, 2);
  EXPECT_EQ(CheckpointReader(dir.file("best.pt")).state().epochs_done, last_is_best ? 2 : 1)
      << resumed_log.str();
  if (last_is_best) {
    EXPECT_NE(resumed_log.str().find("repaired best.pt"), std::string::npos);
  }
}

// Issue 9 D5: a fresh run refuses a directory holding another run's files but no last.pt.
TEST(Trainer, FreshRunRefusesAnotherRunsFiles) {
  const data::Dataset ds = testing::tiny_dataset(40);
  RunConfig cfg = testing::tiny_config();
  cfg.train.epochs = 1;
  TempDir dir("fresh_refuses");
  std::ofstream(dir.file("best.pt")) << "precious";
  std::ofstream(dir.file("metrics.csv")) << "precious";
  std::ofstream(dir.file("notes.txt")) << "not ours";
  std::ostringstream log;
  try {
    train(cfg, ds, "tiny", quiet(dir.str()), log);
    FAIL() << "expected a refusal";
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("best.pt, metrics.csv"), std::string::npos) << e.what();
  }
  EXPECT_EQ(read_file(dir.file("best.pt")), "precious");
  // Files liftkit does not write, and the same config.toml (a run killed in epoch 1), are fine.
  TempDir ok("fresh_ok");
  std::ofstream(ok.file("notes.txt")) << "not ours";
  std::ofstream(ok.file("config.toml")) << config_to_toml(cfg);
  EXPECT_NO_THROW(train(cfg, ds, "tiny", quiet(ok.str()), log));
}

// Issue 9 D15 and D14: the run directory is locked; stale temporary files are removed.
TEST(Trainer, LocksTheRunDirectoryAndRemovesStaleTempFiles) {
  const data::Dataset ds = testing::tiny_dataset(40);
  RunConfig cfg = testing::tiny_config();
  cfg.train.epochs = 1;
  TempDir dir("lock");
  {
    // Another process's lock (flock conflicts between two open() descriptions in one process too).
    const int fd = ::open(dir.str().c_str(), O_RDONLY | O_DIRECTORY);
    ASSERT_GE(fd, 0);
    ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);
    std::ostringstream log;
    try {
      train(cfg, ds, "tiny", quiet(dir.str()), log);
      FAIL() << "expected a refusal";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("another liftkit process"), std::string::npos) << e.what();
    }
    ::close(fd);
  }
  EXPECT_EQ(dir.files(), std::vector<std::string>{});
  // pid 999999999 is above every pid_max: its temporary file is stale; ours is kept.
  const std::string stale = dir.file("last.pt.tmp-999999999");
  const std::string live = dir.file("notes.tmp-" + std::to_string(::getpid()));
  std::ofstream(stale) << "half a checkpoint";
  std::ofstream(live) << "being written";
  std::ostringstream log;
  train(cfg, ds, "tiny", quiet(dir.str()), log);
  EXPECT_FALSE(std::filesystem::exists(stale));
  EXPECT_TRUE(std::filesystem::exists(live));
  EXPECT_NE(log.str().find("removed " + stale), std::string::npos) << log.str();
}

// Issue 9 D6 and D13: a resume that would train on other data or another recipe is refused
// naming the keys (unless allowed); another thread count only warns.
TEST(Trainer, ResumeRefusesChangedInputsAndWarnsOnThreads) {
  const data::Dataset ds = testing::tiny_dataset(40);
  RunConfig cfg = testing::tiny_config();
  TempDir dir("changed");
  TrainOptions first = quiet(dir.str());
  first.stop_after_epochs = 1;
  std::ostringstream log;
  train(cfg, ds, "tiny", first, log);
  const TrainingState saved = CheckpointReader(dir.file("last.pt")).state();
  EXPECT_EQ(saved.facts.intra_op_threads, torch::get_num_threads());
  EXPECT_EQ(saved.facts.processes, 1);
  EXPECT_EQ(saved.facts.data_fingerprint, "synthetic");
  EXPECT_EQ(saved.config_toml.find("# run:"), std::string::npos) << "the facts are fields, not config lines";
  TrainOptions again = quiet(dir.str());
  again.resume = true;
  again.stop_after_epochs = 1;
  for (const auto& [key, change] : std::vector<std::pair<std::string, std::string>>{
           {"train.lr", "train.lr=0.01"}, {"data.downsample", "data.downsample=2"}}) {
    try {
      train(resume_config(dir.str(), {change}), ds, "tiny", again, log);
      ADD_FAILURE() << "expected a refusal of " << change;
    } catch (const UsageError& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("--allow-changes"), std::string::npos) << e.what();
    }
  }
  // train.epochs may be raised; a new thread count is reported.
  const int threads = torch::get_num_threads();
  torch::set_num_threads(threads == 1 ? 2 : 1);
  std::ostringstream warned;
  again.stop_after_epochs = 2;
  EXPECT_NO_THROW(train(resume_config(dir.str(), {"train.epochs=3"}), ds, "tiny", again, warned));
  torch::set_num_threads(threads);
  EXPECT_NE(warned.str().find("will not be bit-identical"), std::string::npos) << warned.str();
  again.allow_changes = true;
  again.stop_after_epochs = 3;
  std::ostringstream allowed;
  EXPECT_NO_THROW(train(resume_config(dir.str(), {"train.lr=0.01", "train.epochs=3"}), ds, "tiny", again, allowed));
  EXPECT_NE(allowed.str().find("train.lr"), std::string::npos) << allowed.str();
}

// Issue 9 D11 / D8: a huge value in the data is reported as a data problem, with its place.
TEST(Trainer, RefusesNonFiniteOrHugeDataValues) {
  RunConfig cfg = testing::tiny_config();
  cfg.train.epochs = 1;
  for (const float bad : {1e30f, std::numeric_limits<float>::quiet_NaN()}) {
    data::Dataset ds = testing::tiny_dataset(40);
    auto& actions = ds.subjects.at("S1").actions;
    auto walking = std::find_if(actions.begin(), actions.end(),
                                [](const auto& a) { return a.first.rfind("Walking", 0) == 0; });
    ASSERT_NE(walking, actions.end());
    walking->second.keypoints_2d.values[7] = bad;
    TempDir dir("huge");
    std::ostringstream log;
    try {
      train(cfg, ds, "tiny.h5", quiet(dir.str()), log);
      ADD_FAILURE() << "expected an error for " << bad;
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("tiny.h5: training data, subject S1 action '" + walking->first), std::string::npos)
          << what;
      EXPECT_EQ(what.find("lower train.lr"), std::string::npos) << what;
    }
  }
}

// Issue 9 D8: absurd model sizes are refused up front, naming the key and the limit.
TEST(Trainer, AbsurdModelSizesAreRefused) {
  models::VideoPose3DOptions o;
  o.channels = 1000000000;
  auto problem = models::find_options_problem(o);
  ASSERT_TRUE(problem.has_value());
  EXPECT_EQ(problem->key, "channels");
  EXPECT_NE(problem->message.find("limit"), std::string::npos) << problem->message;
  o.channels = 20000;  // under the channel limit, but ~4e9 parameters
  problem = models::find_options_problem(o);
  ASSERT_TRUE(problem.has_value());
  EXPECT_NE(problem->message.find("parameters"), std::string::npos) << problem->message;
  o.channels = 1024;
  o.filter_widths = std::vector<int64_t>(12, 3);  // 531441 frames
  problem = models::find_options_problem(o);
  ASSERT_TRUE(problem.has_value());
  EXPECT_EQ(problem->key, "filter_widths");
  o.filter_widths = {3, 3, 3, 3, 3};
  EXPECT_FALSE(models::find_options_problem(o).has_value());  // the published 243-frame model
}

}  // namespace
}  // namespace liftkit::train
