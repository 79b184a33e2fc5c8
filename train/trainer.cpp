// The training loop (see trainer.h). Per epoch: schedules from the epoch number, torch
// reseeded from (seed, epoch), one pass of the sampler through train_step, validation of
// the Dense variant, then last.pt (atomic), best.pt / epoch_NNN.pt (links), metrics, plot.
#include "train/trainer.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>

#include "data/error.h"
#include "data/synth.h"
#include "data/atomic_file.h"
#include "train/run_files.h"
#include "train/schedule.h"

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

// The checkpoint's model is the config's: same family, fields and joint counts; a
// checkpoint written before joint layouts were recorded has none and matches any.
bool same_model(const models::ModelConfig& saved, const models::ModelConfig& wanted) {
  if (saved.joints.parents.empty()) {
    models::ModelConfig relaxed = wanted;
    relaxed.joints.parents.clear();
    relaxed.joints.joints_left.clear();
    relaxed.joints.joints_right.clear();
    return saved == relaxed;
  }
  return saved == wanted;
}

void set_learning_rate(torch::optim::Adam& optimizer, double lr) {
  for (auto& group : optimizer.param_groups())
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
}

struct EpochLoss {
  double sum_m = 0;     // sum over samples of the loss, metres
  int64_t samples = 0;  // output frames
};

// One pass of the sampler; the caller has set lr, BN momentum, torch's seed.
EpochLoss train_epoch(models::LiftingModel& model, torch::optim::Adam& optimizer,
                      data::ChunkSampler& sampler, data::Batch& batch, torch::Device device,
                      ProgressBar& progress, int64_t epoch) {
  model->train();
  sampler.start_epoch();
  EpochLoss loss;
  int64_t step = 0;
  while (sampler.next(batch)) {
    const double loss_m = train_step(model, optimizer, batch, device);
    ++step;
    if (!std::isfinite(loss_m))
      throw Error(fmt::format("epoch {} step {}: the training loss is {}; lower train.lr", epoch + 1,
                              step, loss_m));
    const int64_t n = batch.size * batch.output_frames;
    loss.sum_m += loss_m * static_cast<double>(n);
    loss.samples += n;
    progress.update(step, loss.samples);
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

double validation_mpjpe_mm(models::LiftingModel& model, const data::SequenceSet& set,
                           torch::Device device) {
  LIFTKIT_ASSERT(set.has_3d(), "validation needs 3D targets");
  torch::NoGradGuard no_grad;
  model->eval();
  const int64_t pad = model->pad(), joints = set.num_joints;
  data::SequenceIterator sequences(set, pad, model->causal_shift());
  data::EvalSequence seq;
  double sum_m = 0;
  int64_t count = 0;
  while (sequences.next(seq)) {
    // inputs: [1, T + 2 pad, J, 2] -> predicted: [1, T, J, 3]
    auto inputs = torch::from_blob(seq.inputs.data(), {1, seq.frames + 2 * pad, joints, 2}).to(device);
    auto target = torch::from_blob(const_cast<float*>(seq.targets), {1, seq.frames, joints, 3}).to(device);
    auto predicted = model->forward(inputs);
    LIFTKIT_ASSERT(predicted.sizes() == target.sizes(), "Dense output must cover every frame");
    sum_m += (predicted - target).norm(2, {-1}).sum().item<double>();
    count += seq.frames * joints;
  }
  LIFTKIT_ASSERT(count > 0, "no validation frames");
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

RunConfig resume_config(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const std::string path = run_dir + "/last.pt";
  if (!fs::exists(path)) throw Error(path + ": no checkpoint to resume from");
  CheckpointReader reader(path);
  TomlDocument doc = parse_toml(reader.state().config_toml, path + " (saved config)");
  for (const auto& o : overrides) apply_toml_override(doc, o);
  return config_from_toml(doc);
}

TrainResult train(const RunConfig& config, const data::Dataset& dataset, const std::string& source,
                  const TrainOptions& options, std::ostream& out) {
  const TrainConfig& tc = config.train;
  const torch::Device device = options.device;
  const std::string& dir = options.run_dir;
  if (dir.empty()) throw UsageError("train: no run directory given");
  const std::string last_path = dir + "/last.pt";
  if (!options.resume && fs::exists(last_path))
    throw UsageError(dir + " already holds a run (last.pt); continue it with --resume " + dir +
                     " or choose another --out");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(dir + ": cannot create the run directory: " + ec.message());

  // Data: sequences prepared once; batches are views of the sampler's reused buffers.
  const data::SequenceSet train_set = data::prepare_sequences(dataset, split_options(config, false), source);
  const data::SequenceSet test_set = data::prepare_sequences(dataset, split_options(config, true), source);

  const models::ModelConfig model_cfg = model_config_for(config, dataset);
  torch::manual_seed(tc.seed);
  models::LiftingModel model = models::make_model(model_cfg, models::Variant::Training);
  models::LiftingModel dense = models::make_model(model_cfg, models::Variant::Dense);
  model->to(device);
  dense->to(device);
  torch::optim::Adam optimizer(model->parameters(),
                               torch::optim::AdamOptions(tc.lr).amsgrad(tc.amsgrad));
  data::ChunkSampler sampler(train_set, chunk_options(config, *model));
  if (sampler.num_chunks() == 0)
    throw Error(fmt::format("{}: no training frames for subjects {}", source,
                            fmt::join(config.data.subjects_train, ",")));

  TrainingState state;
  state.config_toml = config_to_toml(config);
  if (options.resume) {
    CheckpointReader reader(last_path, device);
    const models::ModelConfig saved = reader.model_config();
    if (!same_model(saved, model_cfg))
      throw Error(last_path + ": the checkpoint's model (" + models::describe(saved) +
                  ") differs from the config's (" + models::describe(model_cfg) + ")");
    reader.load_model(model);
    reader.load_optimizer(optimizer);
    const TrainingState saved_state = reader.state();
    state.epochs_done = saved_state.epochs_done;
    state.history = saved_state.history;
    sampler.set_rng_state(saved_state.sampler_rng);
  }
  data::write_text_atomically(dir + "/config.toml", state.config_toml);

  out << fmt::format("model: {} | receptive field {} frames | {} parameters | {:.4f} GFLOP per training frame\n",
                     models::describe(model_cfg), model->receptive_field(), models::count_parameters(*model),
                     models::training_flops_per_frame(model_cfg) * 1e-9);
  out << fmt::format("data: {} | train {} ({} frames, {} sequences) | test {} ({} frames, {} sequences)\n",
                     source, fmt::join(config.data.subjects_train, ","), train_set.total_frames(),
                     train_set.sequences.size(), fmt::join(config.data.subjects_test, ","),
                     test_set.total_frames(), test_set.sequences.size());
  out << fmt::format("run: {} | device {} | {} steps of {} per epoch | {}\n", dir, device.str(),
                     sampler.num_batches(), tc.batch_size,
                     state.epochs_done > 0 ? fmt::format("resuming after epoch {}", state.epochs_done)
                                           : std::string("fresh start"));
  if (state.epochs_done >= tc.epochs)
    out << fmt::format("nothing to train: {} of {} epochs are done (raise it with --set train.epochs=N)\n",
                       state.epochs_done, tc.epochs);
  out.flush();

  double best_val = std::numeric_limits<double>::infinity();
  for (const auto& m : state.history) best_val = std::min(best_val, m.val_mpjpe_mm);

  data::Batch batch;
  for (int64_t epoch = state.epochs_done; epoch < tc.epochs; ++epoch) {
    if (options.stop_after_epochs >= 0 && epoch >= options.stop_after_epochs) break;
    const auto start = Clock::now();
    const double lr = lr_at_epoch(tc, epoch), bn_momentum = bn_momentum_at_epoch(tc, epoch);
    set_learning_rate(optimizer, lr);
    model->set_bn_momentum(bn_momentum);
    torch::manual_seed(epoch_seed(tc.seed, epoch));

    ProgressBar progress(options.progress, fmt::format("epoch {}/{}", epoch + 1, tc.epochs),
                         sampler.num_batches());
    const EpochLoss loss = train_epoch(model, optimizer, sampler, batch, device, progress, epoch);
    const double train_seconds = seconds_since(start);
    progress.note(fmt::format("validating on {} frames", test_set.total_frames()));
    copy_weights(model, dense);
    const double val_mm = validation_mpjpe_mm(dense, test_set, device);
    progress.finish();

    EpochMetrics m;
    m.epoch = epoch + 1;
    m.train_mpjpe_mm = 1000.0 * loss.sum_m / static_cast<double>(loss.samples);
    m.val_mpjpe_mm = val_mm;
    m.lr = lr;
    m.bn_momentum = bn_momentum;
    m.seconds = seconds_since(start);
    m.samples_per_s = static_cast<double>(loss.samples) / train_seconds;
    state.history.push_back(m);
    state.epochs_done = epoch + 1;
    state.lr = lr_at_epoch(tc, epoch + 1);
    state.bn_momentum = bn_momentum_at_epoch(tc, epoch + 1);
    state.sampler_rng = sampler.rng_state();

    write_checkpoint(last_path, model, optimizer, state);
    if (val_mm < best_val) {
      best_val = val_mm;
      publish_copy(last_path, dir + "/best.pt");
    }
    if (tc.checkpoint_every > 0 && (epoch + 1) % tc.checkpoint_every == 0)
      publish_copy(last_path, dir + "/" + epoch_checkpoint_name(epoch + 1));
    write_run_files(dir, state.history);
    out << epoch_summary(m, tc.epochs) << "\n";
    out.flush();
  }

  TrainResult result;
  result.history = state.history;
  result.model = model;
  return result;
}

}  // namespace liftkit::train
