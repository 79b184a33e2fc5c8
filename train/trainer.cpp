// The training job's setup and epoch loop (see trainer.h). Per epoch: schedules from the
// epoch number, torch reseeded from (seed, epoch), one pass of the sampler through
// train_step, validation of the Dense variant, then last.pt (atomic), best.pt /
// epoch_NNN.pt (links), metrics, plot. The run directory, resume checks, data-parallel
// step context and stop signals have rooms of their own (run_dir.h, resume.h,
// data_parallel.h, stop_signals.h).
#include "train/trainer.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>

#include "core/error.h"
#include "data/synth.h"
#include "core/atomic_file.h"
#include "core/fault_injection.h"
#include "models/layers.h"
#include "models/precision.h"
#include "train/data_parallel.h"
#include "train/resume.h"
#include "train/run_dir.h"
#include "train/run_files.h"
#include "train/semi_supervised.h"
#include "train/schedule.h"
#include "train/stop_signals.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The torch seed of epoch `epoch`: dropout masks are drawn from torch's default generator,
// so seeding it per epoch from (seed, epoch) makes every epoch reproducible on its own and
// a resumed run needs no generator state from the checkpoint.
uint64_t epoch_seed(uint64_t seed, int64_t epoch) {
  uint64_t x = seed ^ (0x9e3779b97f4a7c15ULL * static_cast<uint64_t>(epoch + 1));
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// torch's default CPU generator, which draws the dropout masks.
torch::Tensor torch_rng_state() {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  return generator.get_state();
}
void set_torch_rng_state(const torch::Tensor& state) {
  auto generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  generator.set_state(state);
}

// Resumed weights must be numbers: NaN weights would only show as a NaN loss later.
void check_finite_parameters(models::LiftingModel& model, const std::string& path) {
  torch::NoGradGuard no_grad;
  for (const auto& p : model->named_parameters())
    if (!torch::isfinite(p.value()).all().item<bool>())
      throw Error(path + ": parameter '" + p.key() + "' holds NaN or infinite values; the checkpoint is damaged");
  for (const auto& b : model->named_buffers())
    if (b.value().is_floating_point() && !torch::isfinite(b.value()).all().item<bool>())
      throw Error(path + ": buffer '" + b.key() + "' holds NaN or infinite values; the checkpoint is damaged");
}

void set_learning_rate(torch::optim::Adam& optimizer, double lr) {
  for (auto& group : optimizer.param_groups())
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
}

struct EpochLoss {
  double sum_m = 0;     // sum over samples of the loss, metres (all ranks)
  int64_t samples = 0;  // output frames (all ranks)
  // With a trajectory model: sums of trajectory x frames, projection x unlabelled frames,
  // bone x unlabelled frames, and the unlabelled frames (all ranks); empty without.
  std::vector<double> extra;
  int64_t steps = 0;    // sampler batches consumed in the epoch (Adam steps, and skipped ones)
  bool stopped = false;  // a stop signal ended the epoch before its last step
  int signal = 0;        // which (SIGINT or SIGTERM; of any rank in a data-parallel run)
};

// A run's trajectory model and semi-supervision: the Dense copy validated each epoch, the
// unlabelled stream and its batch, and what each step adds (train/step.h).
struct SemiState {
  StepExtras extras;
  models::LiftingModel dense{nullptr};          // the trajectory model's Dense variant
  std::unique_ptr<data::EndlessChunkStream> stream;  // unlabelled 2D; null without unlabelled subjects
  data::Batch unlabeled;
  int64_t warmup = 0;
  std::array<float, 3> start_root{};  // the mean training root: the model's output bias at the start
};

// One pass of the sampler; the caller has set lr, BN momentum, torch's seed. `resumed`
// continues a mid-epoch checkpoint: its steps are replayed through the sampler (not
// trained) and torch's generator is set to `rng` before the next step.
// `semi` (a trajectory model, perhaps an unlabelled stream) adds those terms to each step.
EpochLoss train_epoch(models::LiftingModel& model, torch::optim::Adam& optimizer,
                      data::ChunkSampler& sampler, data::Batch& batch, torch::Device device,
                      ProgressBar& progress, int64_t epoch, const EpochLoss& resumed,
                      const torch::Tensor& rng, StepContext& parallel, SemiState* semi) {
  model->train();
  if (semi != nullptr) semi->extras.trajectory->train();
  sampler.start_epoch();
  EpochLoss loss = resumed;
  if (semi != nullptr && loss.extra.empty()) loss.extra.assign(4, 0.0);
  for (int64_t i = 0; i < resumed.steps; ++i) {
    if (!sampler.next(batch))
      throw Error(fmt::format("the mid-epoch checkpoint holds {} steps of epoch {}, which has only {}",
                              resumed.steps, epoch + 1, i));
    if (semi != nullptr && semi->stream) semi->stream->skip();
  }
  if (resumed.steps > 0 && rng.defined()) set_torch_rng_state(rng);
  int64_t& step = loss.steps;
  const int64_t steps_per_epoch = sampler.num_batches();
  const int world = parallel.world();
  const models::Precision precision = parallel.precision;
  while (sampler.next(batch)) {
    ++step;
    // A rank needs at least two chunks (training-mode BatchNorm): a last batch smaller than
    // that on some rank is skipped by every rank (at most 2 x ranks - 1 chunks per epoch).
    const bool skip = world > 1 && batch.global_size < 2 * world;
    double loss_m = 0.0;
    std::array<double, 3> step_extra{0, 0, 0};  // trajectory, projection, bone terms of this step
    if (!skip) {
      parallel.fault.at_step(parallel.rank(), ++parallel.steps_run);
      if (parallel.rank() > 0) torch::manual_seed(epoch_seed(parallel.dropout_seed, step));
      if (semi == nullptr) {
        loss_m = train_step(model, optimizer, batch, device, /*times=*/nullptr, parallel.gradients, precision);
      } else {
        if (semi->stream) semi->stream->next(semi->unlabeled);
        StepLosses parts;
        loss_m = train_step(model, optimizer, batch, device, /*times=*/nullptr, parallel.gradients, precision,
                            &semi->extras, &parts);
        step_extra = {parts.trajectory, parts.projection, parts.bone_m};
      }
      parallel.broadcast_buffers();
    } else if (semi != nullptr && semi->stream) {
      semi->stream->skip();  // every step draws one unlabelled batch, trained or not
    }
    if (!std::isfinite(loss_m))
      throw Error(fmt::format("epoch {} step {}: the training loss is {} although every data value is "
                              "finite and within +-1e4; lower train.lr",
                              epoch + 1, step, loss_m));
    int64_t n = skip ? 0 : batch.size * batch.output_frames;
    double sum_m = loss_m * static_cast<double>(n);
    int signal = pending_stop_signal();
    std::vector<double> extra;
    if (semi != nullptr) {
      const bool unlabeled = !skip && semi->stream && semi->extras.unlabeled_losses;
      const double nu = unlabeled ? static_cast<double>(semi->unlabeled.size * semi->unlabeled.output_frames) : 0.0;
      auto term = [](double v, double weight) { return std::isnan(v) ? 0.0 : v * weight; };
      extra = {term(step_extra[0], static_cast<double>(n)), term(step_extra[1], nu), term(step_extra[2], nu), nu};
    }
    reduce_step(parallel, sum_m, n, signal, semi != nullptr ? &extra : nullptr);
    loss.sum_m += sum_m;
    loss.samples += n;
    for (size_t i = 0; i < extra.size(); ++i) loss.extra[i] += extra[i];
    progress.update(step, loss.samples);
    if (signal != 0 && step < steps_per_epoch) {
      loss.stopped = true;
      loss.signal = signal;
      break;
    }
  }
  return loss;
}

}  // namespace

void copy_weights(models::LiftingModel& from, models::LiftingModel& to) {
  torch::NoGradGuard no_grad;
  auto copy_all = [](const torch::OrderedDict<std::string, torch::Tensor>& src,
                     torch::OrderedDict<std::string, torch::Tensor> dst, const char* what) {
    LIFTKIT_ASSERT(src.size() == dst.size(),
                   fmt::format("the two variants have {} and {} {}", src.size(), dst.size(), what));
    for (const auto& item : src) {
      torch::Tensor* d = dst.find(item.key());
      LIFTKIT_ASSERT(d != nullptr, std::string(what) + " '" + item.key() + "' missing in the other variant");
      LIFTKIT_ASSERT(d->sizes() == item.value().sizes(), std::string(what) + " '" + item.key() + "' shape");
      d->copy_(item.value());
    }
  };
  copy_all(from->named_parameters(), to->named_parameters(), "parameters");
  copy_all(from->named_buffers(), to->named_buffers(), "buffers");
}

namespace {

// Sums error(seq, inputs) -> (metres summed, items) over this rank's share of `set` (the
// sequences whose first frame falls in its share of all frames; every sequence alone) with
// `model`'s padding, all-reduced over the group: every rank returns the same sums.
template <class F>
std::pair<double, int64_t> sum_over_sequences(models::LiftingModel& model, const data::SequenceSet& set,
                                              torch::Device device, ProcessGroup* group, F&& error) {
  torch::NoGradGuard no_grad;
  model->eval();
  const int64_t pad = model->pad(), joints = set.num_joints;
  data::SequenceIterator sequences(set, pad, model->causal_shift());
  data::EvalSequence seq;
  double sum_m = 0;
  int64_t count = 0;
  const int rank = group ? group->rank() : 0, world = group ? group->size() : 1;
  const int64_t total = set.total_frames();
  int64_t first_frame = 0;
  while (sequences.next(seq)) {
    const int64_t owner = world == 1 ? 0 : first_frame * world / std::max<int64_t>(total, 1);
    first_frame += seq.frames;
    if (owner != rank) continue;
    // inputs: [1, T + 2 pad, J, 2]
    auto inputs = torch::from_blob(seq.inputs.data(), {1, seq.frames + 2 * pad, joints, 2}).to(device);
    const auto [sum, items] = error(seq, model->forward(inputs));
    sum_m += sum;
    count += items;
  }
  if (group != nullptr) {
    torch::Tensor t = torch::tensor({sum_m, static_cast<double>(count)}, torch::kDouble);
    group->all_reduce_sum(t);
    sum_m = t[0].item<double>();
    count = static_cast<int64_t>(std::llround(t[1].item<double>()));
  }
  LIFTKIT_ASSERT(count > 0, "no validation frames");
  return {sum_m, count};
}

}  // namespace

double validation_mpjpe_mm(models::LiftingModel& model, const data::SequenceSet& set,
                           torch::Device device, ProcessGroup* group) {
  LIFTKIT_ASSERT(set.has_3d(), "validation needs 3D targets");
  const int64_t joints = set.num_joints;
  const auto [sum_m, count] = sum_over_sequences(
      model, set, device, group, [&](const data::EvalSequence& seq, const torch::Tensor& predicted) {
        auto target = torch::from_blob(const_cast<float*>(seq.targets), {1, seq.frames, joints, 3}).to(device);
        LIFTKIT_ASSERT(predicted.sizes() == target.sizes(), "Dense output must cover every frame");
        return std::pair<double, int64_t>{(predicted - target).norm(2, {-1}).sum().item<double>(), seq.frames * joints};
      });
  return 1000.0 * sum_m / static_cast<double>(count);
}

double validation_trajectory_mm(models::LiftingModel& trajectory, const data::SequenceSet& set,
                                torch::Device device, ProcessGroup* group) {
  LIFTKIT_ASSERT(!set.root_3d.empty(), "trajectory validation needs root positions");
  const auto [sum_m, count] = sum_over_sequences(
      trajectory, set, device, group, [&](const data::EvalSequence& seq, const torch::Tensor& predicted) {
        auto target = torch::from_blob(const_cast<float*>(set.root_3d.data()) + seq.sequence->offset * 3,
                                       {1, seq.frames, 1, 3}).to(device);
        LIFTKIT_ASSERT(predicted.sizes() == target.sizes(), "Dense output must cover every frame");
        return std::pair<double, int64_t>{(predicted - target).norm(2, {-1}).sum().item<double>(), seq.frames};
      });
  return 1000.0 * sum_m / static_cast<double>(count);
}

models::ModelConfig model_config_for(const RunConfig& config, const data::Dataset& dataset) {
  models::ModelConfig m = config.model;
  m.joints = models::joint_layout(dataset.skeleton);
  return m;
}

data::Dataset load_run_data(const DataConfig& config, const std::string& path_override,
                            std::string& source) {
  const std::string path = path_override.empty() ? config.path : path_override;
  if (!path.empty()) {
    source = path;
    return data::read_dataset(path);
  }
  source = fmt::format("synthetic data (seed {}, {} frames per action)", config.synth.seed,
                       config.synth.frames);
  return data::synthesize(config.synth);
}

namespace {

// A receptive field longer than every training sequence would train on windows that are
// mostly edge padding: refused, naming the longest sequence.
void check_receptive_field(const models::LiftingModelImpl& model, const data::SequenceSet& set,
                           const std::string& source) {
  int64_t longest = 0;
  for (const data::Sequence& q : set.sequences) longest = std::max(longest, q.frames);
  if (!set.sequences.empty() && model.receptive_field() > longest)
    throw UsageError(fmt::format("model.filter_widths give a receptive field of {} frames, longer than every "
                                 "training sequence of {} (the longest has {} frames); use narrower filter_widths "
                                 "or longer sequences", model.receptive_field(), source, longest));
}

// The trajectory loss weighs by 1 / the root's depth: every training root must be in front
// of its camera.
void check_root_depths(const data::SequenceSet& set, const std::string& source) {
  for (const data::Sequence& q : set.sequences)
    for (int64_t t = 0; t < q.frames; ++t) {
      const float z = set.root_3d[static_cast<size_t>((q.offset + t) * 3 + 2)];
      if (!(z > 0.01f))
        throw Error(fmt::format("{}: subject {} action '{}' camera {} frame {}: the root is {} m from the camera "
                                "plane (depth); the trajectory model needs roots in front of the camera (> 0.01 m)",
                                source, q.subject, q.action, q.camera, t, z));
    }
}

}  // namespace

namespace {

// Dropout seeds differ per rank (rank 0 keeps the single-process seed).
uint64_t rank_seed(uint64_t seed, int rank) {
  return rank == 0 ? seed : epoch_seed(seed ^ 0x5bd1e995ULL, -1 - static_cast<int64_t>(rank));
}

// What the epoch loop reads besides the objects it trains.
struct EpochLoop {
  const TrainConfig& tc;
  const TrainOptions& options;  // its run_dir, device and process group
  const data::SequenceSet& test_set;
};

// The epochs from state.epochs_done to train.epochs (or options.stop_after_epochs): per
// epoch the schedules and seeds from the epoch number, one pass of the sampler, validation
// of the Dense variant, then last.pt (atomic), best.pt / epoch_NNN.pt (links) and the run
// files. A stop signal ends it at a step (a mid-epoch last.pt) or at the epoch's end.
TrainResult run_epochs(const EpochLoop& job, models::LiftingModel& model, models::LiftingModel& dense,
                       torch::optim::Adam& optimizer, data::ChunkSampler& sampler, TrainingState& state,
                       StepContext& parallel, SemiState* semi, std::ostream& out) {
  const TrainConfig& tc = job.tc;
  const TrainOptions& options = job.options;
  const std::string& dir = options.run_dir;
  const std::string last_path = dir + "/last.pt";
  const data::SequenceSet& test_set = job.test_set;
  const int rank = parallel.rank();
  const bool writer = rank == 0;  // rank 0 alone writes last.pt, best.pt, epoch_NNN.pt and the run files
  const torch::Device device = options.device;
  ProcessGroup* const group = options.group;
  double best_val = std::numeric_limits<double>::infinity();
  for (const auto& m : state.history) best_val = std::min(best_val, m.val_mpjpe_mm);

  state.sampler_rng = sampler.rng_state();  // a mid-epoch checkpoint of epoch 1 needs it too
  if (semi != nullptr && semi->stream) state.unlabeled_sampler = semi->stream->state();
  models::LiftingModel* const trajectory = semi != nullptr ? &semi->extras.trajectory : nullptr;
  TrainResult result;
  const StopSignals stop_signals;
  data::Batch batch;
  for (int64_t epoch = state.epochs_done; epoch < tc.epochs; ++epoch) {
    if (options.stop_after_epochs >= 0 && epoch >= options.stop_after_epochs) break;

    const auto start = Clock::now();
    const double lr = lr_at_epoch(tc, epoch), bn_momentum = bn_momentum_at_epoch(tc, epoch);
    set_learning_rate(optimizer, lr);
    model->set_bn_momentum(bn_momentum);
    if (semi != nullptr) {
      semi->extras.trajectory->set_bn_momentum(bn_momentum);
      semi->extras.unlabeled_losses = semi->stream != nullptr && epoch >= semi->warmup;
    }
    torch::manual_seed(epoch_seed(tc.seed, epoch));
    parallel.dropout_seed = epoch_seed(rank_seed(tc.seed, rank), epoch);

    ProgressBar progress(writer ? options.progress : ProgressBar::Mode::Off,
                         fmt::format("epoch {}/{}", epoch + 1, tc.epochs), sampler.num_batches());
    EpochLoss resumed;
    resumed.sum_m = state.epoch_loss_sum_m;
    resumed.samples = state.epoch_samples;
    resumed.steps = state.steps_in_epoch;
    resumed.extra = state.epoch_extra_sums;
    const EpochLoss loss = train_epoch(model, optimizer, sampler, batch, device, progress, epoch, resumed,
                                       state.torch_rng, parallel, semi);
    state.steps_in_epoch = 0;
    state.epoch_loss_sum_m = 0;
    state.epoch_samples = 0;
    state.torch_rng = torch::Tensor();
    state.epoch_extra_sums.clear();
    if (loss.stopped) {
      // A mid-epoch checkpoint: the sampler state stays the one this epoch started from.
      progress.finish();
      TrainingState partial = state;
      partial.steps_in_epoch = loss.steps;
      partial.epoch_loss_sum_m = loss.sum_m;
      partial.epoch_samples = loss.samples;
      partial.torch_rng = torch_rng_state();
      partial.epoch_extra_sums = loss.extra;
      partial.lr = lr;
      partial.bn_momentum = bn_momentum;
      if (writer) write_checkpoint(last_path, model, optimizer, partial, trajectory);
      result.stop_signal = loss.signal;
      out << fmt::format("stopped by {} after step {} of {} of epoch {}/{}: last.pt holds the run up to "
                         "that step (a resume continues from it bit-identically)\n",
                         signal_name(result.stop_signal), loss.steps, sampler.num_batches(), epoch + 1, tc.epochs);
      break;
    }
    const double train_seconds = seconds_since(start);
    progress.note(fmt::format("validating on {} frames", test_set.total_frames()));
    copy_weights(model, dense);
    const double val_mm = validation_mpjpe_mm(dense, test_set, device, group);
    double val_root_mm = std::nan("");
    if (semi != nullptr) {
      copy_weights(semi->extras.trajectory, semi->dense);
      val_root_mm = validation_trajectory_mm(semi->dense, test_set, device, group);
    }
    progress.finish();

    EpochMetrics m;
    m.epoch = epoch + 1;
    m.train_mpjpe_mm = 1000.0 * loss.sum_m / static_cast<double>(loss.samples);
    m.val_mpjpe_mm = val_mm;
    m.lr = lr;
    m.bn_momentum = bn_momentum;
    m.seconds = seconds_since(start);
    m.samples_per_s = static_cast<double>(loss.samples - resumed.samples) / train_seconds;
    if (semi != nullptr) {
      m.train_trajectory = loss.extra[0] / static_cast<double>(loss.samples);
      m.val_trajectory_mm = val_root_mm;
      if (loss.extra[3] > 0) {
        if (semi->extras.projection) m.train_projection = loss.extra[1] / loss.extra[3];
        if (semi->extras.bone_length) m.train_bone_m = loss.extra[2] / loss.extra[3];
      }
    }
    state.history.push_back(m);
    state.epochs_done = epoch + 1;
    state.lr = lr_at_epoch(tc, epoch + 1);
    state.bn_momentum = bn_momentum_at_epoch(tc, epoch + 1);
    state.sampler_rng = sampler.rng_state();
    if (semi != nullptr && semi->stream) state.unlabeled_sampler = semi->stream->state();

    if (writer) {
      write_checkpoint(last_path, model, optimizer, state, trajectory);
      core::crash_point("after_last_pt");
      if (val_mm < best_val) core::publish_copy(last_path, dir + "/best.pt");
      if (tc.checkpoint_every > 0 && (epoch + 1) % tc.checkpoint_every == 0)
        core::publish_copy(last_path, dir + "/" + epoch_checkpoint_name(epoch + 1));
      write_run_files(dir, state.history);
    }
    best_val = std::min(best_val, val_mm);
    // A signal that arrived while validating or writing this epoch's files stops here; one
    // after the summary line (which a watcher may be waiting for) stops inside the next epoch.
    // Ranks agree: one rank's signal stops them all.
    int pending_signal = pending_stop_signal();
    if (group != nullptr) {
      double no_loss = 0;
      int64_t no_samples = 0;
      reduce_step(parallel, no_loss, no_samples, pending_signal);
    }
    out << epoch_summary(m, tc.epochs) << "\n";
    if (pending_signal != 0 && epoch + 1 < tc.epochs) {
      result.stop_signal = pending_signal;
      out << fmt::format("stopped by {} after epoch {}/{}: last.pt holds it\n", signal_name(pending_signal),
                         epoch + 1, tc.epochs);
    }
    out.flush();
    if (result.stop_signal != 0) break;
  }

  result.history = state.history;
  result.model = model;
  return result;
}

TrainResult train_locked(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                         const TrainOptions& options, std::ostream& out) {
  const TrainConfig& tc = config.train;
  ProcessGroup* const group = options.group;
  const int rank = group ? group->rank() : 0, world = group ? group->size() : 1;
  const bool writer = rank == 0;  // rank 0 alone writes the run's files
  const torch::Device device = options.device;
  const std::string& dir = options.run_dir;
  const std::string last_path = dir + "/last.pt";
  if (!options.resume && fs::exists(last_path))
    throw UsageError(dir + " already holds a run (last.pt); continue it with --resume " + dir +
                     " or choose another --out");
  const std::string config_text = config_to_toml(config);
  if (!options.resume) check_fresh_run_dir(dir, config_text);
  if (writer) core::remove_stale_temp_files(dir, out);

  // Data: sequences prepared once; batches are views of the sampler's reused buffers.
  const data::SequenceSet train_set = data::prepare_sequences(dataset, split_options(config, false), source);
  const data::SequenceSet test_set = data::prepare_sequences(dataset, split_options(config, true), source);
  data::check_sequence_values(train_set, source, "training");
  data::check_sequence_values(test_set, source, "validation");

  const models::ModelConfig model_cfg = model_config_for(config, dataset);
  torch::manual_seed(tc.seed);
  models::LiftingModel model = models::make_model(model_cfg, models::Variant::Training);
  models::LiftingModel dense = models::make_model(model_cfg, models::Variant::Dense);
  model->to(device);
  dense->to(device);
  // The trajectory model (after the pose model, so the pose model's initial weights are
  // those of a run without one), and one Adam over both, as VideoPose3D.
  std::unique_ptr<SemiState> semi;
  std::vector<torch::Tensor> parameters = model->parameters();
  if (config.has_trajectory()) {
    semi = std::make_unique<SemiState>();
    const models::ModelConfig traj_cfg = trajectory_model_config(config, *model);
    semi->extras = step_extras(config, models::make_model(traj_cfg, models::Variant::Training), dataset.skeleton.parents);
    semi->dense = models::make_model(traj_cfg, models::Variant::Dense);
    semi->extras.trajectory->to(device);
    semi->dense->to(device);
    semi->warmup = tc.warmup;
    check_root_depths(train_set, source);
    semi->start_root = mean_root(train_set, tc.augment_flip);
    set_output_bias(semi->extras.trajectory, semi->start_root);
    for (const auto& p : semi->extras.trajectory->parameters()) parameters.push_back(p);
  }
  torch::optim::Adam optimizer(parameters, torch::optim::AdamOptions(tc.lr).amsgrad(tc.amsgrad));
  data::ChunkSampler sampler(train_set, chunk_options(config, *model));
  sampler.set_shard(rank, world);
  if (sampler.num_chunks() == 0)
    throw Error(fmt::format("{}: no training frames for subjects {}", source,
                            fmt::join(config.data.subjects_train, ",")));
  check_receptive_field(*model, train_set, source);
  data::SequenceSet unlabeled_set;
  if (config.semi_supervised()) {
    unlabeled_set = data::prepare_sequences(dataset, unlabeled_split_options(config), source);
    data::check_sequence_values(unlabeled_set, source, "unlabelled");
    semi->stream = std::make_unique<data::EndlessChunkStream>(unlabeled_set, unlabeled_chunk_options(config, *model));
    semi->stream->set_shard(rank, world);
    semi->extras.unlabeled = &semi->unlabeled;
    if (semi->stream->num_chunks() == 0)
      throw Error(fmt::format("{}: no frames for the unlabelled subjects {}", source,
                              fmt::join(config.data.subjects_unlabeled, ",")));
  }

  TrainingState state;
  state.config_toml = config_text;
  state.facts = run_facts_now(config, world);
  if (options.resume) {
    CheckpointReader reader(last_path, device);
    check_same_model(last_path, reader.model_config(), model_cfg);
    const TrainingState saved = reader.state();
    check_resume(last_path, saved, config, state.facts, options.allow_changes, out);
    reader.load_model(model);
    check_finite_parameters(model, last_path);
    if (semi != nullptr) {
      if (!reader.has_trajectory())
        throw UsageError(last_path + ": the run has no trajectory model, but the config asks for one "
                                     "(train.trajectory or data.subjects_unlabeled)");
      check_same_model(last_path + " (trajectory model)", reader.trajectory_config(), semi->extras.trajectory->config());
      reader.load_trajectory(semi->extras.trajectory);
      check_finite_parameters(semi->extras.trajectory, last_path);
    } else if (reader.has_trajectory()) {
      throw UsageError(last_path + ": the run has a trajectory model, but the config asks for none");
    }
    reader.load_optimizer(optimizer);
    state.epochs_done = saved.epochs_done;
    state.history = saved.history;
    state.steps_in_epoch = saved.steps_in_epoch;
    state.epoch_loss_sum_m = saved.epoch_loss_sum_m;
    state.epoch_samples = saved.epoch_samples;
    state.torch_rng = writer ? saved.torch_rng : torch::Tensor();  // rank 0's dropout stream
    state.epoch_extra_sums = saved.epoch_extra_sums;
    sampler.set_rng_state(saved.sampler_rng);
    if (semi != nullptr && semi->stream) {
      if (saved.unlabeled_sampler.empty())
        throw Error(last_path + ": no unlabelled sampler state, but the config has unlabelled subjects");
      semi->stream->set_state(saved.unlabeled_sampler);
    }
    // A mid-epoch last.pt does not hold an epoch's final weights: nothing to publish from it
    // (the process that wrote it repaired best.pt and epoch_NNN.pt when it started).
    if (!writer) {
    } else if (state.steps_in_epoch == 0) {
      repair_run_files(dir, last_path, state, tc, out);
    } else {
      write_run_files(dir, state.history);
    }
  }
  if (writer) core::write_text_atomically(dir + "/config.toml", config_text);

  // Data parallel: identical replicas to start from (rank 0's), the gradient all-reduce,
  // and BatchNorm statistics over all ranks with train.sync_bn.
  torch::nn::Module trained;  // the modules data-parallel training keeps in step
  trained.register_module("pose", model.ptr());
  if (semi != nullptr) trained.register_module("trajectory", semi->extras.trajectory.ptr());
  DataParallel data_parallel(group, trained, tc.sync_bn, models::parse_precision(tc.precision));
  StepContext& parallel = data_parallel.context();
  const int threads = torch::get_num_threads();

  out << fmt::format("model: {} | receptive field {} frames | {} parameters | {:.4f} GFLOP per training frame\n",
                     models::describe(model_cfg), model->receptive_field(), models::count_parameters(*model),
                     models::training_flops_per_frame(model_cfg) * 1e-9);
  out << fmt::format("data: {} | train {} ({} frames, {} sequences) | test {} ({} frames, {} sequences)\n",
                     source, fmt::join(config.data.subjects_train, ","), train_set.total_frames(),
                     train_set.sequences.size(), fmt::join(config.data.subjects_test, ","),
                     test_set.total_frames(), test_set.sequences.size());
  if (semi != nullptr)
    out << fmt::format("trajectory: {} | receptive field {} frames | {} parameters | the mean training root "
                       "scores {:.1f} mm on the test subjects{}\n",
                       models::describe(semi->extras.trajectory->config()), semi->extras.trajectory->receptive_field(),
                       models::count_parameters(*semi->extras.trajectory),
                       mean_root_error_mm(test_set, semi->start_root),
                       semi->stream ? fmt::format(" | unlabelled {} ({} frames, {} sequences; 2D only) from epoch {}{}{}",
                                                  fmt::join(config.data.subjects_unlabeled, ","),
                                                  unlabeled_set.total_frames(), unlabeled_set.sequences.size(),
                                                  tc.warmup + 1, tc.projection_loss ? (tc.linear_projection ? ", linear projection" : ", projection") : "",
                                                  tc.bone_length_loss ? ", bone lengths" : "")
                                    : std::string());
  if (const std::string w = models::bf16_warning(models::parse_precision(tc.precision), device); !w.empty())
    out << w << "\n";
  out << fmt::format("run: {} | device {}{} | {} steps of {} per epoch | {}\n", dir, device.str(),
                     group == nullptr ? std::string()
                                      : fmt::format(" | {} processes ({}, {} threads each, {:.2f} MiB of gradients "
                                                    "all-reduced per step in {} bucket{}{})",
                                                    world, group->backend(), threads,
                                                    static_cast<double>(data_parallel.gradients()->bytes_per_step()) / (1 << 20),
                                                    data_parallel.gradients()->buckets(),
                                                    data_parallel.gradients()->buckets() > 1 ? "s" : "",
                                                    tc.sync_bn ? ", BatchNorm synchronised" : ""),
                     sampler.num_batches(), tc.batch_size,
                     state.steps_in_epoch > 0
                         ? fmt::format("resuming at step {} of epoch {}", state.steps_in_epoch + 1,
                                       state.epochs_done + 1)
                     : state.epochs_done > 0 ? fmt::format("resuming after epoch {}", state.epochs_done)
                                             : std::string("fresh start"));
  if (state.epochs_done >= tc.epochs)
    out << fmt::format("nothing to train: {} of {} epochs are done (raise it with --set train.epochs=N)\n",
                       state.epochs_done, tc.epochs);
  out.flush();

  const EpochLoop job{config.train, options, test_set};
  return run_epochs(job, model, dense, optimizer, sampler, state, parallel, semi.get(), out);
}

}  // namespace

TrainResult train(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                  const TrainOptions& options, std::ostream& out) {
  const std::string& dir = options.run_dir;
  if (dir.empty()) throw UsageError("train: no run directory given");
  const bool writer = options.group == nullptr || options.group->rank() == 0;
  std::unique_ptr<RunDirLock> lock;
  if (writer) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw Error(dir + ": cannot create the run directory: " + ec.message());
    lock = std::make_unique<RunDirLock>(dir);
  }
  std::ostringstream discarded;  // ranks other than 0 write nothing
  try {
    try {
      return train_locked(config, dataset, source, options, writer ? out : discarded);
    } catch (const c10::Error& e) {
      // LibTorch's own message names no file or key and carries a C++ backtrace.
      throw Error(fmt::format("{}: training failed inside LibTorch (model {}, data {}): {}", dir,
                              config.model.family(), source, e.what_without_backtrace()));
    }
  } catch (const std::exception& e) {
    // The other ranks are waiting for this one: tell them why it stops.
    if (options.group != nullptr) options.group->report_failure(e.what());
    throw;
  }
}

}  // namespace liftkit::train
