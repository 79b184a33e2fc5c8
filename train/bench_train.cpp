// `liftkit bench train` (see bench_train.h): the trainer's own step (train_step), timed per
// phase after a warm-up; medians over the timed steps.
#include "train/bench_train.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <chrono>
#include <vector>

#include "core/bench_stats.h"
#include "core/error.h"
#include "data/sampler.h"
#include "train/step.h"
#include "train/trainer.h"

namespace liftkit::train {

BenchTrainResult bench_train(const RunConfig& config, const data::Dataset& dataset,
                             const std::string& source, const BenchTrainOptions& options,
                             std::ostream& out) {
  if (options.batches < 1) throw UsageError("bench train: --batches must be >= 1");
  if (options.warmup < 0) throw UsageError("bench train: --warmup must be >= 0");
  const torch::Device device = options.device;
  const data::SequenceSet set = data::prepare_sequences(dataset, split_options(config, false), source);

  const models::ModelConfig model_cfg = model_config_for(config, dataset);
  torch::manual_seed(config.train.seed);
  models::LiftingModel model = models::make_model(model_cfg, models::Variant::Training);
  model->to(device);
  model->train();
  model->set_bn_momentum(config.train.bn_momentum_start);
  torch::optim::Adam optimizer(model->parameters(),
                               torch::optim::AdamOptions(config.train.lr).amsgrad(config.train.amsgrad));
  data::ChunkSampler sampler(set, chunk_options(config, *model));
  if (sampler.num_chunks() == 0) throw Error(source + ": no training frames");
  sampler.start_epoch();

  using Clock = std::chrono::steady_clock;
  data::Batch batch;
  std::vector<double> step_ms, sampler_ms, forward_ms, backward_ms, optimizer_ms, rate;
  for (int64_t i = 0; i < options.warmup + options.batches; ++i) {
    const auto t0 = Clock::now();
    if (!sampler.next(batch)) {  // wrap around: a new epoch
      sampler.start_epoch();
      sampler.next(batch);
    }
    const double sample_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    StepTimes t;
    train_step(model, optimizer, batch, device, &t);
    if (i < options.warmup) continue;
    const double total_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    step_ms.push_back(total_ms);
    sampler_ms.push_back(sample_ms);
    forward_ms.push_back(t.forward_ms);
    backward_ms.push_back(t.backward_ms);
    optimizer_ms.push_back(t.optimizer_ms);
    rate.push_back(static_cast<double>(batch.size * batch.output_frames) / (total_ms * 1e-3));
  }

  BenchTrainResult r;
  r.batch_size = config.train.batch_size;
  r.samples_per_s = core::median(rate);
  r.step_ms = core::median(step_ms);
  r.sampler_ms = core::median(sampler_ms);
  r.forward_ms = core::median(forward_ms);
  r.backward_ms = core::median(backward_ms);
  r.optimizer_ms = core::median(optimizer_ms);
  const double flops = models::training_flops_per_frame(model_cfg);
  r.gflop_per_s = 3.0 * flops * r.samples_per_s * 1e-9;
  r.peak_rss_mib = core::proc_status_mib("VmHWM");

  out << fmt::format("model: {}, receptive field {}, {} parameters\n", models::describe(model_cfg),
                     model->receptive_field(), models::count_parameters(*model));
  out << fmt::format("data: {} ({} training frames); batch {} output frames; device {}; {} threads\n",
                     source, set.total_frames(), config.train.batch_size, device.str(),
                     at::get_num_threads());
  out << fmt::format("steps: {} warm-up + {} timed\n", options.warmup, options.batches);
  out << fmt::format("samples/s (median step): {:.0f}\n", r.samples_per_s);
  out << fmt::format(
      "step: {:.1f} ms = sampler {:.1f} + forward {:.1f} + backward {:.1f} + optimizer {:.1f} (medians)\n",
      r.step_ms, r.sampler_ms, r.forward_ms, r.backward_ms, r.optimizer_ms);
  out << fmt::format("achieved: {:.1f} GFLOP/s (3 x {:.4f} GFLOP per frame forward)\n", r.gflop_per_s,
                     flops * 1e-9);
  out << fmt::format("peak memory (VmHWM): {:.0f} MiB\n", r.peak_rss_mib);
  return r;
}

}  // namespace liftkit::train
