// Checkpoints: exact round trip of weights, optimizer and state; atomic replacement (a
// failed write leaves the previous last.pt intact and no temporary file behind).
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <csignal>
#include <fstream>
#include <iterator>
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"
#include "test_util.h"
#include "tests/common/zip_reseal.h"
#include "core/atomic_file.h"
#include "train/checkpoint.h"
#include "train/run_files.h"

namespace liftkit::train {
namespace {

using testing::TempDir;

models::ModelConfig tiny_model() {
  models::ModelConfig m;
  m.get<models::VideoPose3DOptions>().filter_widths = {3, 3};
  m.get<models::VideoPose3DOptions>().channels = 8;
  return m;
}

// One Adam step on a random batch, so the optimizer has state (step, moments).
void step_once(models::LiftingModel& model, torch::optim::Adam& optimizer, uint64_t seed) {
  torch::manual_seed(seed);
  model->train();
  auto x = torch::randn({4, model->receptive_field(), 17, 2});
  auto loss = model->forward(x).square().mean();
  optimizer.zero_grad();
  loss.backward();
  optimizer.step();
}

TrainingState sample_state(int64_t epochs_done) {
  TrainingState s;
  s.epochs_done = epochs_done;
  s.lr = 9.5e-4;
  s.bn_momentum = 0.0925;
  s.sampler_rng = "12345 678 rng-state";
  s.config_toml = "[train]\nepochs = 3\n";
  for (int64_t e = 1; e <= epochs_done; ++e)
    s.history.push_back(EpochMetrics{e, 100.0 / e, 110.0 / e, 1e-3, 0.1, 1.5, 1234.5});
  return s;
}

TEST(Checkpoint, RoundTripsWeightsOptimizerAndState) {
  TempDir dir("roundtrip");
  torch::manual_seed(1);
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
  step_once(model, optimizer, 10);
  const TrainingState state = sample_state(2);
  write_checkpoint(dir.file("last.pt"), model, optimizer, state);
  EXPECT_EQ(dir.files(), std::vector<std::string>{"last.pt"});

  CheckpointReader reader(dir.file("last.pt"));
  const models::ModelConfig cfg = reader.model_config();
  EXPECT_EQ(cfg.get<models::VideoPose3DOptions>().filter_widths, tiny_model().get<models::VideoPose3DOptions>().filter_widths);
  EXPECT_EQ(cfg.get<models::VideoPose3DOptions>().channels, 8);
  torch::manual_seed(2);  // different init: loading must overwrite every tensor
  auto loaded = models::make_model(cfg, models::Variant::Training);
  reader.load_model(loaded);
  EXPECT_TRUE(testing::identical(*model, *loaded));
  torch::optim::Adam loaded_optimizer(loaded->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
  reader.load_optimizer(loaded_optimizer);
  const TrainingState back = reader.state();
  EXPECT_EQ(back.epochs_done, 2);
  EXPECT_EQ(back.lr, state.lr);
  EXPECT_EQ(back.bn_momentum, state.bn_momentum);
  EXPECT_EQ(back.sampler_rng, state.sampler_rng);
  EXPECT_EQ(back.config_toml, state.config_toml);
  ASSERT_EQ(back.history.size(), 2u);
  EXPECT_EQ(back.history[1].epoch, 2);
  EXPECT_EQ(back.history[1].val_mpjpe_mm, 55.0);
  EXPECT_EQ(back.history[1].samples_per_s, 1234.5);

  // Every Adam moment (and step count) back bit for bit.
  const auto params = model->parameters(), loaded_params = loaded->parameters();
  ASSERT_EQ(params.size(), loaded_params.size());
  for (size_t i = 0; i < params.size(); ++i) {
    const auto& a = static_cast<const torch::optim::AdamParamState&>(
        *optimizer.state().at(c10::guts::to_string(params[i].unsafeGetTensorImpl())));
    const auto& b = static_cast<const torch::optim::AdamParamState&>(
        *loaded_optimizer.state().at(c10::guts::to_string(loaded_params[i].unsafeGetTensorImpl())));
    EXPECT_EQ(a.step(), b.step()) << "parameter " << i;
    EXPECT_TRUE(torch::equal(a.exp_avg(), b.exp_avg())) << "parameter " << i;
    EXPECT_TRUE(torch::equal(a.exp_avg_sq(), b.exp_avg_sq())) << "parameter " << i;
    EXPECT_TRUE(torch::equal(a.max_exp_avg_sq(), b.max_exp_avg_sq())) << "parameter " << i;
  }
  // And the same next step from both, bit for bit. (This once failed in about 1 run in 6:
  // the fused BN's bits depended on a buffer's address through FMA contraction, now off
  // for liftkit's kernels, models/CMakeLists.txt.)
  step_once(model, optimizer, 11);
  step_once(loaded, loaded_optimizer, 11);
  EXPECT_TRUE(testing::identical(*model, *loaded));
}

TEST(Checkpoint, FailedWriteKeepsThePreviousFileAndLeavesNoTemp) {
  TempDir dir("atomic");
  torch::manual_seed(1);
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  step_once(model, optimizer, 10);
  const std::string path = dir.file("last.pt");
  write_checkpoint(path, model, optimizer, sample_state(1));

  // Make every write past 1 KiB fail (EFBIG), as a full disk would; this works as root too,
  // unlike a read-only directory.
  step_once(model, optimizer, 12);
  struct rlimit saved {};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  auto* old_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = saved;
  small.rlim_cur = 1024;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  std::string message;
  try {
    write_checkpoint(path, model, optimizer, sample_state(2));
  } catch (const Error& e) {
    message = e.what();
  }
  ::setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, old_handler);

  EXPECT_NE(message.find(path + ": cannot write"), std::string::npos) << message;
  EXPECT_EQ(dir.files(), std::vector<std::string>{"last.pt"});
  CheckpointReader reader(path);
  EXPECT_EQ(reader.state().epochs_done, 1);  // the previous checkpoint, intact
}

TEST(Checkpoint, ErrorsNameTheFile) {
  TempDir dir("errors");
  torch::manual_seed(1);
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  const std::string missing_dir = dir.file("no/such/dir/last.pt");
  try {
    write_checkpoint(missing_dir, model, optimizer, sample_state(1));
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing_dir), std::string::npos) << e.what();
  }
  const std::string junk = dir.file("junk.pt");
  std::ofstream(junk) << "not a checkpoint";
  try {
    CheckpointReader reader(junk);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(junk + ": no zip end-of-central-directory record; expected a liftkit "
                                                 "checkpoint"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW(CheckpointReader(dir.file("absent.pt")), Error);
}

TEST(Checkpoint, PublishedCopiesSurviveReplacingTheSource) {
  TempDir dir("publish");
  core::write_text_atomically(dir.file("last.pt"), "epoch 1");
  core::publish_copy(dir.file("last.pt"), dir.file("best.pt"));
  core::write_text_atomically(dir.file("last.pt"), "epoch 2");
  std::ifstream best(dir.file("best.pt"));
  std::string text((std::istreambuf_iterator<char>(best)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text, "epoch 1");
  EXPECT_EQ(dir.files(), (std::vector<std::string>{"best.pt", "last.pt"}));
  EXPECT_EQ(epoch_checkpoint_name(7), "epoch_007.pt");
  EXPECT_EQ(epoch_checkpoint_name(120), "epoch_120.pt");
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

// An edited checkpoint: first as it is, which the archive check refuses naming the entry
// (core/zip_check.h), then resealed (every CRC-32 recomputed) so that the check under test,
// liftkit's own checksums, sees the edit.
void write_edited(const std::string& path, std::string bytes) {
  write_bytes(path, bytes);
  const std::string unsealed = [&] {
    try {
      CheckpointReader reader(path);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  }();
  EXPECT_EQ(unsealed.rfind(path + ": damaged: the CRC-32 of archive entry '", 0), 0u) << unsealed;
  liftkit::testing::reseal_zip(bytes);
  write_bytes(path, bytes);
}

// The message of the liftkit::Error `f` throws, "UsageError: ..." for a UsageError (a bad
// checkpoint must not exit 2), "" for none.
template <class F>
std::string data_error_of(F&& f) {
  try {
    f();
  } catch (const UsageError& e) {
    return std::string("UsageError: ") + e.what();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Issue 9 D3: a byte flipped in the middle of the largest tensor of a checkpoint file is
// reported as damage, naming the file, instead of loading as wrong weights (which --resume
// trained on and eval scored at 440,000 mm).
TEST(Checkpoint, FlippedByteInsideATensorIsReportedAsDamage) {
  TempDir dir("damaged");
  torch::manual_seed(1);
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  step_once(model, optimizer, 3);
  const std::string path = dir.file("last.pt");
  write_checkpoint(path, model, optimizer, sample_state(1));

  torch::Tensor largest;
  for (const auto& p : model->named_parameters())
    if (!largest.defined() || p.value().numel() > largest.numel()) largest = p.value();
  const torch::Tensor data = largest.detach().contiguous();
  const size_t nbytes = data.numel() * data.element_size();
  std::string bytes = read_bytes(path);
  const size_t at = bytes.find(std::string(static_cast<const char*>(data.data_ptr()), 64));
  ASSERT_NE(at, std::string::npos);
  bytes[at + nbytes / 2] ^= 0x40;
  write_edited(path, bytes);

  CheckpointReader reader(path);
  const models::ModelConfig cfg = reader.model_config();
  auto restored = models::make_model(cfg, models::Variant::Training);
  const std::string msg = data_error_of([&] { reader.load_model(restored); });
  EXPECT_EQ(msg.rfind(path + ": the model weights (model/weights/...) do not match the checksum", 0), 0u)
      << msg;
  EXPECT_NE(msg.find("the file is damaged"), std::string::npos) << msg;
}

// Issue 9 D18: a damaged model config inside a checkpoint is a data error (exit 1) that names
// the checkpoint, not a bare "checkpoint: ..." (or a usage error).
TEST(Checkpoint, DamagedModelConfigNamesTheFile) {
  TempDir dir("damaged_config");
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  const std::string path = dir.file("last.pt");
  write_checkpoint(path, model, optimizer, sample_state(1));
  const std::string bytes = read_bytes(path);
  const size_t family = bytes.find("videopose3d");
  ASSERT_NE(family, std::string::npos);
  // dropout 0.25 as the pickle's big-endian double, after its key.
  const size_t dropout = bytes.find(std::string("\x3F\xD0\0\0\0\0\0\0", 8),
                                    bytes.find("model/config/dropout"));
  ASSERT_NE(dropout, std::string::npos);
  const std::vector<std::pair<size_t, std::string>> cases = {
      {family + 10, ": 'model/config/family': unknown model family 'videopose3x'"},
      {dropout + 7, ": the model config values (model/config/...) do not match the checksum"}};
  for (const auto& [at, expected] : cases) {
    std::string damaged = bytes;
    damaged[at] = at == family + 10 ? 'x' : '\x01';
    write_edited(path, damaged);
    CheckpointReader reader(path);
    const std::string msg = data_error_of([&] { reader.model_config(); });
    EXPECT_EQ(msg.rfind(path + expected, 0), 0u) << msg;
  }
}

// Issue 9: the optimizer state and the run facts (thread count, processes, data
// fingerprint) are covered by checksums too: a flipped byte in Adam's moments or in the
// data fingerprint is damage, not a resume from a silently different state.
TEST(Checkpoint, FlippedByteInOptimizerStateOrRunFactsIsReportedAsDamage) {
  TempDir dir("damaged_state");
  torch::manual_seed(1);
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
  step_once(model, optimizer, 3);
  TrainingState state = sample_state(1);
  state.facts = {1, 1, "4096 bytes, first MiB fnv1a64 0123456789abcdef"};
  const std::string path = dir.file("last.pt");
  write_checkpoint(path, model, optimizer, state);
  const std::string bytes = read_bytes(path);

  // Adam's first moment of the largest parameter, found by its bytes.
  torch::Tensor largest;
  for (const auto& p : model->parameters())
    if (!largest.defined() || p.numel() > largest.numel()) largest = p;
  const auto& adam = static_cast<const torch::optim::AdamParamState&>(
      *optimizer.state().at(c10::guts::to_string(largest.unsafeGetTensorImpl())));
  const torch::Tensor moment = adam.exp_avg().contiguous();
  const size_t moment_at = bytes.find(std::string(static_cast<const char*>(moment.data_ptr()), 64));
  ASSERT_NE(moment_at, std::string::npos);
  const size_t facts_at = bytes.find("first MiB fnv1a64 0123456789abcdef");
  ASSERT_NE(facts_at, std::string::npos);

  {  // undamaged: everything loads
    CheckpointReader reader(path);
    auto restored = models::make_model(reader.model_config(), models::Variant::Training);
    reader.load_model(restored);
    torch::optim::Adam restored_optimizer(restored->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
    EXPECT_EQ(data_error_of([&] { reader.load_optimizer(restored_optimizer); }), "");
    EXPECT_EQ(data_error_of([&] { reader.state(); }), "");
  }
  std::string damaged = bytes;
  damaged[moment_at + static_cast<size_t>(moment.numel() * 2)] ^= 0x40;
  write_edited(path, damaged);
  {
    CheckpointReader reader(path);
    auto restored = models::make_model(reader.model_config(), models::Variant::Training);
    reader.load_model(restored);
    torch::optim::Adam restored_optimizer(restored->parameters(), torch::optim::AdamOptions(1e-3).amsgrad(true));
    const std::string msg = data_error_of([&] { reader.load_optimizer(restored_optimizer); });
    EXPECT_EQ(msg.rfind(path + ": the optimizer state (optimizer/...", 0), 0u) << msg;
    EXPECT_NE(msg.find("the file is damaged"), std::string::npos) << msg;
  }
  damaged = bytes;
  damaged[facts_at + 18] = '7';  // the fingerprint's first hex digit
  write_edited(path, damaged);
  {
    CheckpointReader reader(path);
    const std::string msg = data_error_of([&] { reader.state(); });
    EXPECT_EQ(msg.rfind(path + ": the training state (liftkit/...", 0), 0u) << msg;
    EXPECT_NE(msg.find("the file is damaged"), std::string::npos) << msg;
  }
}

// The run facts round-trip as fields; a checkpoint from before they had keys carried them
// as "# run:" lines of its saved config, which still read (and its checksum still holds).
TEST(Checkpoint, RunFactsAreFieldsAndOldConfigLinesStillRead) {
  TempDir dir("facts");
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  TrainingState state = sample_state(1);
  state.facts = {3, 2, "synthetic"};
  write_checkpoint(dir.file("new.pt"), model, optimizer, state);
  const TrainingState back = CheckpointReader(dir.file("new.pt")).state();
  EXPECT_EQ(back.facts.intra_op_threads, 3);
  EXPECT_EQ(back.facts.processes, 2);
  EXPECT_EQ(back.facts.data_fingerprint, "synthetic");
  EXPECT_EQ(back.config_toml, state.config_toml);

  TrainingState old = sample_state(1);  // facts unrecorded: no keys written
  old.config_toml += "# run: intra_op_threads = 4\n# run: data_fingerprint = synthetic\n# run: processes = 2\n";
  write_checkpoint(dir.file("old.pt"), model, optimizer, old);
  const TrainingState legacy = CheckpointReader(dir.file("old.pt")).state();
  EXPECT_EQ(legacy.facts.intra_op_threads, 4);
  EXPECT_EQ(legacy.facts.processes, 2);
  EXPECT_EQ(legacy.facts.data_fingerprint, "synthetic");

  TrainingState none = sample_state(1);  // neither: unrecorded, and a resume compares nothing
  write_checkpoint(dir.file("none.pt"), model, optimizer, none);
  EXPECT_FALSE(CheckpointReader(dir.file("none.pt")).state().facts.recorded());
}

// A mid-epoch checkpoint (SIGINT/SIGTERM) keeps the step, the partial loss and torch's
// generator state exactly.
TEST(Checkpoint, RoundTripsAMidEpochState) {
  TempDir dir("mid_epoch");
  auto model = models::make_model(tiny_model(), models::Variant::Training);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(1e-3));
  TrainingState state = sample_state(1);
  state.steps_in_epoch = 17;
  state.epoch_loss_sum_m = 123.456789012345;
  state.epoch_samples = 4352;
  state.torch_rng = torch::randint(0, 256, {5056}, torch::kUInt8);
  write_checkpoint(dir.file("last.pt"), model, optimizer, state);
  const TrainingState back = CheckpointReader(dir.file("last.pt")).state();
  EXPECT_EQ(back.steps_in_epoch, 17);
  EXPECT_EQ(back.epoch_loss_sum_m, state.epoch_loss_sum_m);
  EXPECT_EQ(back.epoch_samples, 4352);
  ASSERT_TRUE(back.torch_rng.defined());
  EXPECT_TRUE(torch::equal(back.torch_rng, state.torch_rng));
  // An epoch-boundary checkpoint has none of it.
  write_checkpoint(dir.file("last.pt"), model, optimizer, sample_state(2));
  EXPECT_EQ(CheckpointReader(dir.file("last.pt")).state().steps_in_epoch, 0);
}

}  // namespace
}  // namespace liftkit::train
