// `liftkit bench train` (see bench_train.h): the trainer's own step (train_step), timed per
// phase after a warm-up; medians over the timed steps.
#include "train/bench_train.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <sstream>
#include <vector>

#include <sys/resource.h>

#include <torch/csrc/autograd/profiler_legacy.h>

#include "core/atomic_file.h"
#include "core/bench_stats.h"
#include "core/error.h"
#include "core/paths.h"
#include "data/sampler.h"
#include "models/layers.h"
#include "models/memory.h"
#include "models/precision.h"
#include "train/semi_supervised.h"
#include "train/step.h"
#include "train/trainer.h"

namespace liftkit::train {

namespace {

// Minor page faults of this process so far (every thread's): a page touched for the first
// time since it was mapped, which the kernel zero-fills.
int64_t minor_page_faults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<int64_t>(u.ru_minflt);
}

// One precision's model, optimizer and per-step readings.
struct Lane {
  explicit Lane(models::Precision p, std::string name = "") : precision(p), label(std::move(name)) {}
  models::Precision precision;
  std::string label;  // semi-supervised benches: which of the four steps
  models::LiftingModel model{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer;
  std::unique_ptr<StepExtras> extras;  // semi-supervised lanes
  std::vector<double> step_ms, forward_ms, backward_ms, optimizer_ms, rate, terms_ms;
};

BenchTrainResult summarise(const Lane& lane, const std::vector<double>& sampler_ms, int64_t batch_size,
                           double flops) {
  BenchTrainResult r;
  r.precision = models::precision_name(lane.precision);
  r.batch_size = batch_size;
  r.samples_per_s = core::median(lane.rate);
  r.step_ms = core::median(lane.step_ms);
  r.sampler_ms = core::median(sampler_ms);
  r.forward_ms = core::median(lane.forward_ms);
  r.backward_ms = core::median(lane.backward_ms);
  r.optimizer_ms = core::median(lane.optimizer_ms);
  if (!lane.terms_ms.empty()) r.unlabeled_terms_ms = core::median(lane.terms_ms);
  r.gflop_per_s = 3.0 * flops * r.samples_per_s * 1e-9;
  r.peak_rss_mib = core::proc_status_mib("VmHWM");
  r.peak_tensor_mib = static_cast<double>(models::cpu_tensor_memory().peak_bytes) / (1024.0 * 1024.0);
  return r;
}

}  // namespace

BenchTrainReport bench_train(const RunConfig& config, const data::Dataset& dataset,
                             const std::string& source, const BenchTrainOptions& options,
                             std::ostream& out) {
  if (options.batches < 1) throw UsageError("bench train: --batches must be >= 1");
  if (options.warmup < 0) throw UsageError("bench train: --warmup must be >= 0");
  if (const auto dir = core::missing_parent_directory(options.profile))  // refused before the steps run
    throw UsageError("bench train: --profile " + options.profile + ": the directory " + *dir + " does not exist");
  const torch::Device device = options.device;
  const data::SequenceSet set = data::prepare_sequences(dataset, split_options(config, false), source);
  const models::Precision precision = models::parse_precision(config.train.precision);
  if (const std::string w = models::bf16_warning(precision, device); !w.empty()) out << w << "\n";

  const models::ModelConfig model_cfg = model_config_for(config, dataset);
  // bf16 runs an fp32 lane beside it: the same initial weights, the same batches.
  // A semi-supervised config: the supervised step beside the semi-supervised one (pose +
  // trajectory on both halves) and that step without its unlabelled terms, at the config's precision.
  const bool semi = config.semi_supervised();
  std::vector<Lane> lanes;
  if (semi) {
    lanes.emplace_back(precision, "supervised");
    lanes.emplace_back(precision, "supervised + trajectory");
    lanes.emplace_back(precision, "semi, no 2D/bone terms");
    lanes.emplace_back(precision, "semi-supervised");
  } else {
    if (precision != models::Precision::kFp32) lanes.emplace_back(models::Precision::kFp32);
    lanes.emplace_back(precision);
  }
  for (size_t k = 0; k < lanes.size(); ++k) {
    Lane& lane = lanes[k];
    torch::manual_seed(config.train.seed);
    lane.model = models::make_model(model_cfg, models::Variant::Training);
    lane.model->to(device);
    lane.model->train();
    lane.model->set_bn_momentum(config.train.bn_momentum_start);
    std::vector<torch::Tensor> parameters = lane.model->parameters();
    if (semi && k > 0) {
      lane.extras = std::make_unique<StepExtras>(step_extras(
          config, models::make_model(trajectory_model_config(config, *lane.model), models::Variant::Training),
          dataset.skeleton.parents));
      lane.extras->trajectory->to(device);
      lane.extras->trajectory->train();
      lane.extras->trajectory->set_bn_momentum(config.train.bn_momentum_start);
      lane.extras->unlabeled_losses = k == 3;
      for (const auto& p : lane.extras->trajectory->parameters()) parameters.push_back(p);
    }
    lane.optimizer = std::make_unique<torch::optim::Adam>(
        parameters, torch::optim::AdamOptions(config.train.lr).amsgrad(config.train.amsgrad));
  }
  const models::LiftingModel& model = lanes.back().model;
  data::ChunkSampler sampler(set, chunk_options(config, *model));
  if (sampler.num_chunks() == 0) throw Error(source + ": no training frames");
  sampler.start_epoch();
  // The unlabelled half (semi-supervised configs).
  data::SequenceSet unlabeled_set;
  std::unique_ptr<data::EndlessChunkStream> stream;
  data::Batch unlabeled;
  if (semi) {
    unlabeled_set = data::prepare_sequences(dataset, unlabeled_split_options(config), source);
    stream = std::make_unique<data::EndlessChunkStream>(unlabeled_set, unlabeled_chunk_options(config, *model));
    if (stream->num_chunks() == 0) throw Error(source + ": no unlabelled frames");
    lanes[2].extras->unlabeled = lanes[3].extras->unlabeled = &unlabeled;
  }

  using Clock = std::chrono::steady_clock;
  // The trace is collected in memory and written once, atomically, after the last step.
  std::ostringstream trace;
  std::unique_ptr<torch::autograd::profiler::RecordProfile> profiler;
  data::Batch batch;
  std::vector<double> sampler_ms;
  int64_t faults_before = 0;
  for (int64_t i = 0; i < options.warmup + options.batches; ++i) {
    if (i == options.warmup) faults_before = minor_page_faults();
    if (i == options.warmup && !options.profile.empty())
      profiler = std::make_unique<torch::autograd::profiler::RecordProfile>(trace);
    const auto t0 = Clock::now();
    if (!sampler.next(batch)) {  // wrap around: a new epoch
      sampler.start_epoch();
      sampler.next(batch);
    }
    const double sample_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    const auto u0 = Clock::now();
    if (stream) stream->next(unlabeled);  // charged to the semi-supervised lanes only
    const double unlabeled_ms = std::chrono::duration<double, std::milli>(Clock::now() - u0).count();
    if (i >= options.warmup) sampler_ms.push_back(sample_ms);
    for (size_t k = 0; k < lanes.size(); ++k) {
      Lane& lane = lanes[(k + static_cast<size_t>(i)) % lanes.size()];  // alternate who goes first
      const auto s0 = Clock::now();
      StepTimes t;
      RECORD_USER_SCOPE(lane.precision == models::Precision::kBf16 ? "bf16 step" : "fp32 step");
      train_step(lane.model, *lane.optimizer, batch, device, &t, /*gradients=*/nullptr, lane.precision,
                 lane.extras.get());
      if (i < options.warmup) continue;
      if (lane.extras && lane.extras->unlabeled_losses) lane.terms_ms.push_back(t.unlabeled_terms_ms);
      // A step's time includes the sampler's, as a training run's does.
      const double total_ms = sample_ms + (lane.extras && lane.extras->unlabeled ? unlabeled_ms : 0.0) +
                              std::chrono::duration<double, std::milli>(Clock::now() - s0).count();
      lane.step_ms.push_back(total_ms);
      lane.forward_ms.push_back(t.forward_ms);
      lane.backward_ms.push_back(t.backward_ms);
      lane.optimizer_ms.push_back(t.optimizer_ms);
      lane.rate.push_back(static_cast<double>(batch.size * batch.output_frames) / (total_ms * 1e-3));
    }
  }

  const int64_t timed_faults = minor_page_faults() - faults_before;
  if (profiler) {
    profiler.reset();  // writes the trace into `trace`
    core::write_text_atomically(options.profile, trace.str());
  }

  const double flops = models::training_flops_per_frame(model_cfg);
  BenchTrainReport report;
  report.result = summarise(lanes.back(), sampler_ms, config.train.batch_size, flops);
  report.page_faults_per_step = static_cast<double>(timed_faults) / static_cast<double>(options.batches);
  if (semi) {
    report.supervised = summarise(lanes[0], sampler_ms, config.train.batch_size, flops);
    report.supervised_trajectory = summarise(lanes[1], sampler_ms, config.train.batch_size, flops);
    report.without_terms = summarise(lanes[2], sampler_ms, config.train.batch_size, flops);
  } else if (lanes.size() > 1) {
    report.fp32 = summarise(lanes.front(), sampler_ms, config.train.batch_size, flops);
    report.speedup = report.result.samples_per_s / report.fp32->samples_per_s;
  }

  out << fmt::format("model: {}, receptive field {}, {} parameters\n", models::describe(model_cfg),
                     model->receptive_field(), models::count_parameters(*model));
  out << fmt::format("data: {} ({} training frames); batch {} output frames; device {}; {} threads ({} in liftkit's "
                     "kernels)\n",
                     source, set.total_frames(), config.train.batch_size, device.str(), at::get_num_threads(),
                     models::kernel_threads());
  out << fmt::format("steps: {} warm-up + {} timed{}\n", options.warmup, options.batches,
                     report.fp32 ? " per precision, fp32 and bf16 interleaved on the same batches" : "");
  auto print = [&](const BenchTrainResult& r, const char* prefix) {
    out << fmt::format("{}samples/s (median step): {:.0f}\n", prefix, r.samples_per_s);
    out << fmt::format(
        "{}step: {:.1f} ms = sampler {:.1f} + forward {:.1f} + backward {:.1f} + optimizer {:.1f} (medians)\n",
        prefix, r.step_ms, r.sampler_ms, r.forward_ms, r.backward_ms, r.optimizer_ms);
    out << fmt::format("{}achieved: {:.1f} GFLOP/s (3 x {:.4f} GFLOP per frame forward)\n", prefix,
                       r.gflop_per_s, flops * 1e-9);
  };
  if (semi) {
    out << fmt::format("unlabelled: {} ({} frames, 2D only); {} + {} chunks per semi-supervised step\n",
                       fmt::join(config.data.subjects_unlabeled, ","), unlabeled_set.total_frames(),
                       config.train.batch_size, config.train.batch_size);
    print(*report.supervised, "supervised ");
    print(*report.supervised_trajectory, "supervised + trajectory ");
    print(*report.without_terms, "semi, no 2D/bone terms ");
    print(report.result, "semi-supervised ");
    out << fmt::format("semi-supervised / supervised step time: {:.2f}x (pose only), {:.2f}x (pose + trajectory, "
                       "the same two models on half the batch)\n",
                       report.result.step_ms / report.supervised->step_ms,
                       report.result.step_ms / report.supervised_trajectory->step_ms);
    out << fmt::format("projection + bone-length terms: forward {:.2f} ms ({:.1f}% of the step); step with them "
                       "- without: {:.1f} ms ({:.1f}%)\n",
                       report.result.unlabeled_terms_ms, 100.0 * report.result.unlabeled_terms_ms / report.result.step_ms,
                       report.result.step_ms - report.without_terms->step_ms,
                       100.0 * (report.result.step_ms - report.without_terms->step_ms) / report.result.step_ms);
  } else if (report.fp32) {
    print(*report.fp32, "fp32 ");
    print(report.result, "bf16 ");
    out << fmt::format("bf16 / fp32 samples/s: {:.2f}x\n", report.speedup);
  } else {
    print(report.result, "");
  }
  out << fmt::format("peak memory (VmHWM): {:.0f} MiB\n", report.result.peak_rss_mib);
  if (report.result.peak_tensor_mib > 0)
    out << fmt::format("peak tensor memory: {:.0f} MiB (CPU tensors live at once; VmHWM adds code, data, other "
                       "buffers and the heap's free gaps)\n",
                       report.result.peak_tensor_mib);
  out << fmt::format("page faults per timed step: {:.0f} (4 KiB pages mapped afresh: {:.1f} MiB)\n",
                     report.page_faults_per_step, report.page_faults_per_step * 4.0 / 1024.0);
  if (!options.profile.empty())
    out << fmt::format("profile of the timed steps: {} (Chrome trace; the timings above include the "
                       "profiler's cost)\n",
                       options.profile);
  return report;
}

}  // namespace liftkit::train
