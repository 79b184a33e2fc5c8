// Checkpoint layout (one LibTorch archive): "model" keys from models::write_model, a nested
// "optimizer" archive (torch::optim serialisation), a nested "liftkit" archive with the
// format tag and the training state, and the per-epoch history as a [E, 7] float64 tensor.
#include "train/checkpoint.h"

#include "core/error.h"
#include "core/atomic_file.h"

namespace liftkit::train {
namespace {

constexpr const char* kFormat = "liftkit-checkpoint";
constexpr int64_t kVersion = 1;
constexpr int64_t kHistoryColumns = 7;

torch::Tensor history_tensor(const std::vector<EpochMetrics>& history) {
  auto t = torch::empty({static_cast<int64_t>(history.size()), kHistoryColumns}, torch::kFloat64);
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < history.size(); ++i) {
    const EpochMetrics& m = history[i];
    const double row[kHistoryColumns] = {static_cast<double>(m.epoch), m.train_mpjpe_mm,
                                         m.val_mpjpe_mm, m.lr, m.bn_momentum, m.seconds,
                                         m.samples_per_s};
    for (int64_t j = 0; j < kHistoryColumns; ++j) a[static_cast<int64_t>(i)][j] = row[j];
  }
  return t;
}

std::vector<EpochMetrics> history_rows(const torch::Tensor& t, const std::string& path) {
  if (t.dim() != 2 || t.size(1) != kHistoryColumns || t.scalar_type() != torch::kFloat64)
    throw Error(path + ": liftkit/history: expected a [E, 7] float64 tensor");
  auto c = t.cpu().contiguous();
  auto a = c.accessor<double, 2>();
  std::vector<EpochMetrics> rows;
  for (int64_t i = 0; i < c.size(0); ++i) {
    rows.push_back(EpochMetrics{static_cast<int64_t>(a[i][0]), a[i][1], a[i][2], a[i][3], a[i][4],
                                a[i][5], a[i][6]});
  }
  return rows;
}

// Runs `read` (a part of the checkpoint: model config, weights, ...) and turns whatever it
// throws into a liftkit::Error that names the file: a bad checkpoint is a data error (exit
// 1), never a usage error, even where models:: reports it as one.
template <class F>
auto reading(const std::string& path, const char* part, F&& read) {
  try {
    return read();
  } catch (const c10::Error& e) {
    throw Error(path + ": " + part + ": " + e.what_without_backtrace());
  } catch (const Error& e) {
    std::string what = e.what();
    const std::string generic = "checkpoint: ";  // models:: does not know the file name
    if (what.rfind(generic, 0) == 0) what = what.substr(generic.size());
    throw Error(path + ": " + what);
  }
}

}  // namespace

void write_checkpoint(const std::string& path, models::LiftingModel& model,
                      const torch::optim::Optimizer& optimizer, const TrainingState& state) {
  torch::serialize::OutputArchive archive;
  models::write_model(archive, model);

  torch::serialize::OutputArchive optimizer_archive;
  optimizer.save(optimizer_archive);
  archive.write("optimizer", optimizer_archive);

  torch::serialize::OutputArchive meta;
  meta.write("format", c10::IValue(std::string(kFormat)));
  meta.write("version", c10::IValue(kVersion));
  meta.write("epochs_done", c10::IValue(state.epochs_done));
  meta.write("lr", c10::IValue(state.lr));
  meta.write("bn_momentum", c10::IValue(state.bn_momentum));
  meta.write("sampler_rng", c10::IValue(state.sampler_rng));
  meta.write("config_toml", c10::IValue(state.config_toml));
  meta.write("history", history_tensor(state.history));
  archive.write("liftkit", meta);

  core::AtomicFile file(path);
  try {
    archive.save_to([&file](const void* data, size_t bytes) -> size_t {
      // Always report success: a short count makes LibTorch throw from a destructor
      // (std::terminate). AtomicFile keeps the first error and commit() reports it.
      file.write(data, bytes);
      return bytes;
    });
  } catch (const c10::Error& e) {
    // A write error is reported (with errno's text) by commit() below.
    if (!file.failed())
      throw Error(path + ": cannot serialise the checkpoint: " + e.what_without_backtrace());
  }
  file.commit();
}

CheckpointReader::CheckpointReader(const std::string& path, torch::Device device) : path_(path) {
  try {
    archive_.load_from(path, device);
  } catch (const c10::Error& e) {
    throw Error(path + ": cannot read as a liftkit checkpoint: " + e.what_without_backtrace());
  }
  torch::serialize::InputArchive meta;
  c10::IValue format;
  if (!archive_.try_read("liftkit", meta) || !meta.try_read("format", format) || !format.isString() ||
      format.toStringRef() != kFormat) {
    throw Error(path + ": not a liftkit training checkpoint (no liftkit/format = \"" +
                std::string(kFormat) + "\")");
  }
  c10::IValue version;
  meta.read("version", version);
  if (!version.isInt() || version.toInt() != kVersion)
    throw Error(path + ": unsupported checkpoint version (expected " + std::to_string(kVersion) + ")");
}

models::ModelConfig CheckpointReader::model_config() {
  return reading(path_, "model config", [&] { return models::read_model_config(archive_); });
}

TrainingState CheckpointReader::state() {
  torch::serialize::InputArchive meta;
  archive_.read("liftkit", meta);
  auto read = [&](const char* key) {
    c10::IValue v;
    if (!meta.try_read(key, v)) throw Error(path_ + ": liftkit/" + key + " is missing");
    return v;
  };
  TrainingState s;
  try {
    s.epochs_done = read("epochs_done").toInt();
    s.lr = read("lr").toDouble();
    s.bn_momentum = read("bn_momentum").toDouble();
    s.sampler_rng = read("sampler_rng").toStringRef();
    s.config_toml = read("config_toml").toStringRef();
  } catch (const c10::Error& e) {
    throw Error(path_ + ": liftkit training state has the wrong type: " + e.what_without_backtrace());
  }
  torch::Tensor history;
  if (!meta.try_read("history", history)) throw Error(path_ + ": liftkit/history is missing");
  s.history = history_rows(history, path_);
  return s;
}

void CheckpointReader::load_model(models::LiftingModel& model) {
  reading(path_, "model weights", [&] { models::read_model_weights(archive_, model); });
}

void CheckpointReader::load_optimizer(torch::optim::Optimizer& optimizer) {
  torch::serialize::InputArchive optimizer_archive;
  try {
    archive_.read("optimizer", optimizer_archive);
    optimizer.load(optimizer_archive);
  } catch (const c10::Error& e) {
    throw Error(path_ + ": optimizer state: " + e.what_without_backtrace());
  }
}

}  // namespace liftkit::train
