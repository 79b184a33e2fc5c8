// Checkpoint layout (one LibTorch archive): "model" keys from models::write_model, a nested
// "optimizer" archive (torch::optim serialisation), a nested "liftkit" archive with the
// format tag and the training state, and the per-epoch history as a [E, 7] float64 tensor.
// models::write_model checksums the model's config and tensors; the rest is covered here:
// "liftkit/optimizer_checksum" over the Adam state (per parameter: step and moments) and
// "liftkit/state_checksum" over the training state (epoch, schedules, sampler RNG, the
// saved config text with its "# run:" facts such as the thread count and data fingerprint,
// the history, the mid-epoch fields). LibTorch checks no zip CRC, so without them a flipped
// byte there would resume silently from a wrong state. Checkpoints without them read unchecked.
#include "train/checkpoint.h"

#include <algorithm>
#include <cstring>

#include "core/error.h"
#include "core/paths.h"
#include "core/zip_check.h"
#include "core/atomic_file.h"
#include "models/checksum.h"

namespace liftkit::train {
namespace {

constexpr const char* kFormat = "liftkit-checkpoint";
constexpr int64_t kVersion = 1;
constexpr int64_t kHistoryColumns = 7;
constexpr int64_t kTrajectoryHistoryColumns = 11;  // + the trajectory and semi-supervised terms

using models::Checksum;  // models/checksum.h

// The run facts of a checkpoint written before they had keys: "# run: key = value" lines
// appended to its saved config (unrecorded where a line is missing).
RunFacts legacy_run_facts(const std::string& config_toml) {
  auto note = [&](const std::string& key) {
    const std::string prefix = "# run: " + key + " = ";
    std::istringstream lines(config_toml);
    for (std::string line; std::getline(lines, line);)
      if (line.rfind(prefix, 0) == 0) return line.substr(prefix.size());
    return std::string();
  };
  auto number = [](const std::string& text) -> int64_t {
    if (text.empty() || text.size() > 9 || text.find_first_not_of("0123456789") != std::string::npos) return 0;
    return std::stoll(text);
  };
  RunFacts f;
  f.intra_op_threads = number(note("intra_op_threads"));
  f.processes = number(note("processes"));
  f.data_fingerprint = note("data_fingerprint");
  return f;
}

// facts_as_keys: the run facts have keys of their own (not so in older checkpoints, whose
// facts are lines of config_toml and covered with it).
int64_t state_checksum(const TrainingState& s, const torch::Tensor& history, bool facts_as_keys) {
  Checksum c;
  c.add(s.epochs_done);
  c.add(s.lr);
  c.add(s.bn_momentum);
  c.add(s.sampler_rng);
  c.add(s.config_toml);
  c.add(history);
  c.add(s.steps_in_epoch);
  if (s.steps_in_epoch > 0) {
    c.add(s.epoch_loss_sum_m);
    c.add(s.epoch_samples);
    c.add(s.torch_rng);
    if (!s.epoch_extra_sums.empty()) c.add(s.epoch_extra_sums);
  }
  if (!s.unlabeled_sampler.empty()) c.add(s.unlabeled_sampler);
  if (facts_as_keys) {
    c.add(s.facts.intra_op_threads);
    c.add(s.facts.processes);
    c.add(s.facts.data_fingerprint);
  }
  return c.value();
}

// Over every parameter's Adam state in parameter order (a parameter without state yet adds
// a marker). The group options are not covered: the trainer sets lr from the epoch.
int64_t optimizer_checksum(const torch::optim::Optimizer& optimizer) {
  Checksum c;
  const auto& states = optimizer.state();
  for (const auto& group : optimizer.param_groups()) {
    for (const auto& p : group.params()) {
      const auto it = states.find(c10::guts::to_string(p.unsafeGetTensorImpl()));
      if (it == states.end()) {
        c.add(std::string("no state"));
        continue;
      }
      if (const auto* a = dynamic_cast<const torch::optim::AdamParamState*>(it->second.get())) {
        c.add(a->step());
        c.add(a->exp_avg());
        c.add(a->exp_avg_sq());
        c.add(a->max_exp_avg_sq());
      }
    }
  }
  return c.value();
}

// [E, 7], or [E, 11] when a row has trajectory terms.
torch::Tensor history_tensor(const std::vector<EpochMetrics>& history) {
  const bool trajectory = std::any_of(history.begin(), history.end(), [](const EpochMetrics& m) { return m.has_trajectory(); });
  const int64_t columns = trajectory ? kTrajectoryHistoryColumns : kHistoryColumns;
  auto t = torch::empty({static_cast<int64_t>(history.size()), columns}, torch::kFloat64);
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < history.size(); ++i) {
    const EpochMetrics& m = history[i];
    const double row[kTrajectoryHistoryColumns] = {static_cast<double>(m.epoch), m.train_mpjpe_mm,
                                                   m.val_mpjpe_mm, m.lr, m.bn_momentum, m.seconds,
                                                   m.samples_per_s, m.train_trajectory, m.val_trajectory_mm,
                                                   m.train_projection, m.train_bone_m};
    for (int64_t j = 0; j < columns; ++j) a[static_cast<int64_t>(i)][j] = row[j];
  }
  return t;
}

std::vector<EpochMetrics> history_rows(const torch::Tensor& t, const std::string& path) {
  if (t.dim() != 2 || (t.size(1) != kHistoryColumns && t.size(1) != kTrajectoryHistoryColumns) ||
      t.scalar_type() != torch::kFloat64)
    throw Error(path + ": liftkit/history: expected a [E, 7] or [E, 11] float64 tensor");
  auto c = t.cpu().contiguous();
  auto a = c.accessor<double, 2>();
  std::vector<EpochMetrics> rows;
  for (int64_t i = 0; i < c.size(0); ++i) {
    EpochMetrics m{static_cast<int64_t>(a[i][0]), a[i][1], a[i][2], a[i][3], a[i][4], a[i][5], a[i][6]};
    if (c.size(1) == kTrajectoryHistoryColumns) {
      m.train_trajectory = a[i][7];
      m.val_trajectory_mm = a[i][8];
      m.train_projection = a[i][9];
      m.train_bone_m = a[i][10];
    }
    rows.push_back(m);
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
                      const torch::optim::Optimizer& optimizer, const TrainingState& state,
                      models::LiftingModel* trajectory) {
  torch::serialize::OutputArchive archive;
  models::write_model(archive, model);
  if (trajectory != nullptr) {
    torch::serialize::OutputArchive nested;
    models::write_model(nested, *trajectory);
    archive.write(models::kTrajectoryArchive, nested);
  }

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
  if (state.facts.recorded()) {
    meta.write("intra_op_threads", c10::IValue(state.facts.intra_op_threads));
    meta.write("processes", c10::IValue(state.facts.processes));
    meta.write("data_fingerprint", c10::IValue(state.facts.data_fingerprint));
  }
  const torch::Tensor history = history_tensor(state.history);
  meta.write("history", history);
  meta.write("steps_in_epoch", c10::IValue(state.steps_in_epoch));
  if (state.steps_in_epoch > 0) {
    meta.write("epoch_loss_sum_m", c10::IValue(state.epoch_loss_sum_m));
    meta.write("epoch_samples", c10::IValue(state.epoch_samples));
    LIFTKIT_ASSERT(state.torch_rng.defined(), "a mid-epoch checkpoint needs torch's generator state");
    meta.write("torch_rng", state.torch_rng);
    if (!state.epoch_extra_sums.empty())
      meta.write("epoch_extra_sums", torch::tensor(state.epoch_extra_sums, torch::kFloat64));
  }
  if (!state.unlabeled_sampler.empty()) meta.write("unlabeled_sampler", c10::IValue(state.unlabeled_sampler));
  meta.write("state_checksum", c10::IValue(state_checksum(state, history, state.facts.recorded())));
  meta.write("optimizer_checksum", c10::IValue(optimizer_checksum(optimizer)));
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
  core::require_regular_file(path, "a liftkit checkpoint (.pt)");  // a FIFO would block the open
  core::verify_zip_archive(path, "a liftkit checkpoint (.pt)");    // every record, not only those read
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
  c10::IValue threads;  // the run facts' first key: absent in older checkpoints
  try {
    s.epochs_done = read("epochs_done").toInt();
    s.lr = read("lr").toDouble();
    s.bn_momentum = read("bn_momentum").toDouble();
    s.sampler_rng = read("sampler_rng").toStringRef();
    s.config_toml = read("config_toml").toStringRef();
    if (meta.try_read("intra_op_threads", threads)) {
      s.facts.intra_op_threads = threads.toInt();
      s.facts.processes = read("processes").toInt();
      s.facts.data_fingerprint = read("data_fingerprint").toStringRef();
    } else {
      s.facts = legacy_run_facts(s.config_toml);
    }
  } catch (const c10::Error& e) {
    throw Error(path_ + ": liftkit training state has the wrong type: " + e.what_without_backtrace());
  }
  torch::Tensor history;
  if (!meta.try_read("history", history)) throw Error(path_ + ": liftkit/history is missing");
  s.history = history_rows(history, path_);
  // A mid-epoch checkpoint (SIGINT/SIGTERM); absent in checkpoints from before they existed.
  c10::IValue steps;
  if (meta.try_read("steps_in_epoch", steps)) {
    if (!steps.isInt() || steps.toInt() < 0)
      throw Error(path_ + ": liftkit/steps_in_epoch must be a non-negative integer");
    s.steps_in_epoch = steps.toInt();
  }
  if (s.steps_in_epoch > 0) {
    try {
      s.epoch_loss_sum_m = read("epoch_loss_sum_m").toDouble();
      s.epoch_samples = read("epoch_samples").toInt();
    } catch (const c10::Error& e) {
      throw Error(path_ + ": liftkit mid-epoch state has the wrong type: " + e.what_without_backtrace());
    }
    if (!meta.try_read("torch_rng", s.torch_rng) || s.torch_rng.scalar_type() != torch::kUInt8)
      throw Error(path_ + ": liftkit/torch_rng (a uint8 tensor) is missing in a mid-epoch checkpoint");
    torch::Tensor sums;
    if (meta.try_read("epoch_extra_sums", sums)) {
      if (sums.dim() != 1 || sums.size(0) != 4 || sums.scalar_type() != torch::kFloat64)
        throw Error(path_ + ": liftkit/epoch_extra_sums: expected a [4] float64 tensor");
      auto c = sums.cpu().contiguous();
      s.epoch_extra_sums.assign(c.data_ptr<double>(), c.data_ptr<double>() + 4);
    }
  }
  c10::IValue unlabeled;
  if (meta.try_read("unlabeled_sampler", unlabeled)) {
    if (!unlabeled.isString()) throw Error(path_ + ": liftkit/unlabeled_sampler must be a string");
    s.unlabeled_sampler = unlabeled.toStringRef();
  }
  c10::IValue stored;
  if (meta.try_read("state_checksum", stored) && (!stored.isInt() || stored.toInt() != state_checksum(s, history, !threads.isNone())))
    throw Error(path_ + ": the training state (liftkit/...: epoch, schedules, sampler state, saved config and "
                        "run facts, history) does not match the checksum written with it: the file is damaged");
  return s;
}

void CheckpointReader::load_model(models::LiftingModel& model) {
  reading(path_, "model weights", [&] { models::read_model_weights(archive_, model); });
}

bool CheckpointReader::has_trajectory() {
  torch::serialize::InputArchive nested;
  return archive_.try_read(models::kTrajectoryArchive, nested);
}

torch::serialize::InputArchive CheckpointReader::trajectory_archive() {
  torch::serialize::InputArchive nested;
  if (!archive_.try_read(models::kTrajectoryArchive, nested))
    throw Error(path_ + ": the checkpoint has no trajectory model");
  return nested;
}

models::ModelConfig CheckpointReader::trajectory_config() {
  torch::serialize::InputArchive nested = trajectory_archive();
  return reading(path_, "trajectory model config", [&] { return models::read_model_config(nested); });
}

void CheckpointReader::load_trajectory(models::LiftingModel& model) {
  torch::serialize::InputArchive nested = trajectory_archive();
  reading(path_, "trajectory model weights", [&] { models::read_model_weights(nested, model); });
}

void CheckpointReader::load_optimizer(torch::optim::Optimizer& optimizer) {
  torch::serialize::InputArchive optimizer_archive;
  try {
    archive_.read("optimizer", optimizer_archive);
    optimizer.load(optimizer_archive);
  } catch (const c10::Error& e) {
    throw Error(path_ + ": optimizer state: " + e.what_without_backtrace());
  }
  torch::serialize::InputArchive meta;
  c10::IValue stored;
  if (archive_.try_read("liftkit", meta) && meta.try_read("optimizer_checksum", stored) &&
      (!stored.isInt() || stored.toInt() != optimizer_checksum(optimizer)))
    throw Error(path_ + ": the optimizer state (optimizer/...: Adam's step and moments) does not match the "
                        "checksum written with it: the file is damaged");
}

}  // namespace liftkit::train
