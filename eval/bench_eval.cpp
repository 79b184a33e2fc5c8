// bench_eval: median-of-repeats timing of the evaluation path on a synthetic sequence.
#include "eval/bench_eval.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/csrc/autograd/profiler_legacy.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/atomic_file.h"
#include "core/bench_stats.h"
#include "core/error.h"
#include "core/paths.h"
#include "data/sampler.h"
#include "eval/evaluate.h"
#include "eval/predict.h"

namespace liftkit::eval {
namespace {

// One synthetic sequence: inputs uniform in [-1, 1], targets ~0.2 m around the root.
data::SequenceSet random_sequence(int64_t frames, int joints, uint64_t seed) {
  torch::manual_seed(seed);
  data::SequenceSet set;
  set.num_joints = joints;
  set.sequences.push_back({"S0", "Bench", "cam", 0, frames});
  const auto x = torch::rand({frames, joints, 2}) * 2 - 1;
  const auto y = torch::randn({frames, joints, 3}) * 0.2;
  set.inputs_2d.assign(x.data_ptr<float>(), x.data_ptr<float>() + x.numel());
  set.targets_3d.assign(y.data_ptr<float>(), y.data_ptr<float>() + y.numel());
  set.root_3d.assign(static_cast<size_t>(frames) * 3, 0.0f);
  return set;
}

// Median seconds of `repeats` timed runs of each workload after one warm-up run of each;
// runs alternate so that background load affects all alike.
std::vector<double> median_seconds(int repeats, const std::vector<std::function<void()>>& runs,
                                   torch::Device device) {
  for (const auto& run : runs) run();  // warm-up: first-touch allocations, thread pool start
  std::vector<std::vector<double>> seconds(runs.size());
  auto time = [&](const std::function<void()>& run) {
    const auto t0 = std::chrono::steady_clock::now();
    run();
    if (device.is_cuda()) torch::cuda::synchronize();
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  for (int i = 0; i < repeats; ++i)
    for (size_t k = 0; k < runs.size(); ++k) seconds[k].push_back(time(runs[k]));
  std::vector<double> out;
  for (const auto& s : seconds) out.push_back(core::median(s));
  return out;
}

}  // namespace

BenchEvalResult bench_eval(const models::ModelConfig& cfg, const BenchEvalOptions& options,
                           std::ostream& out) {
  if (options.frames < 1 || options.repeats < 1 || options.window_frames < 1 ||
      options.long_frames < 0)
    throw UsageError(fmt::format(
        "bench eval: expected frames >= 1, repeats >= 1, window_frames >= 1 and "
        "long_frames >= 0, got {}, {}, {}, {}",
        options.frames, options.repeats, options.window_frames, options.long_frames));
  if (const auto dir = core::missing_parent_directory(options.profile))  // refused before the runs
    throw UsageError("bench eval: --profile " + options.profile + ": the directory " + *dir + " does not exist");

  if (const std::string w = models::bf16_warning(options.precision, options.device); !w.empty()) out << w << "\n";
  torch::manual_seed(options.seed);
  auto model = models::make_model(cfg, models::Variant::Dense);
  model->to(options.device);
  model->eval();
  const int64_t R = model->receptive_field();
  const int J = static_cast<int>(cfg.joints.num_joints_in);
  if (cfg.joints.num_joints_out != cfg.joints.num_joints_in)
    throw UsageError("bench eval: needs num_joints_in == num_joints_out (targets are random poses)");

  EvalOptions eval_options;
  eval_options.tta = false;
  eval_options.window_frames = options.window_frames;
  eval_options.precision = options.precision;

  const auto set = random_sequence(options.frames, J, options.seed);
  const double baseline_mb = core::proc_status_mib("VmRSS");
  BenchEvalResult result;
  result.peak_reset = core::reset_peak_rss();

  // (a) The windowed Dense forward alone, on the iterator's padded inputs.
  data::SequenceIterator iterator(set, model->pad(), model->causal_shift());
  data::EvalSequence seq;
  iterator.next(seq);
  const auto inputs = torch::from_blob(seq.inputs.data(), {options.frames + R - 1, J, 2}).to(options.device);
  auto forward_in = [&](models::Precision precision, torch::Tensor* keep) {
    c10::InferenceMode no_autograd;
    models::ScopedPrecision guard(precision, options.device);
    std::vector<torch::Tensor> parts;
    for (int64_t s = 0; s < options.frames; s += options.window_frames) {
      const int64_t w = std::min(options.window_frames, options.frames - s);
      const auto pred = predict_window(model, inputs.narrow(0, s, w + R - 1), torch::Tensor());
      LIFTKIT_ASSERT(pred.size(0) == w, "forward returned the wrong number of frames");
      if (keep != nullptr) parts.push_back(pred.to(torch::kCPU));
    }
    if (keep != nullptr) *keep = torch::cat(parts);
  };
  // (b) evaluate(): windows, forward and the four metrics, as `liftkit eval` runs them.
  auto evaluation_in = [&](models::Precision precision) {
    EvalOptions o = eval_options;
    o.precision = precision;
    const auto report = evaluate(model, set, o);
    LIFTKIT_ASSERT(report.total_frames() == options.frames, "evaluate skipped frames");
  };
  const bool side_by_side = options.precision != models::Precision::kFp32;
  std::vector<std::function<void()>> runs{[&] { forward_in(options.precision, nullptr); },
                                          [&] { evaluation_in(options.precision); }};
  if (side_by_side) {
    runs.push_back([&] { forward_in(models::Precision::kFp32, nullptr); });
    runs.push_back([&] { evaluation_in(models::Precision::kFp32); });
  }
  const std::vector<double> seconds = median_seconds(options.repeats, runs, options.device);
  result.peak_rss_mb = core::proc_status_mib("VmHWM");
  if (!options.profile.empty()) {  // untimed: the profiler's own cost stays out of the figures
    std::ostringstream trace;
    {
      torch::autograd::profiler::RecordProfile profiler(trace);
      forward_in(options.precision, nullptr);
    }
    core::write_text_atomically(options.profile, trace.str());
  }

  const double flops = models::dense_flops_per_frame(cfg);
  const double frames = static_cast<double>(options.frames);
  result.forward_fps = frames / seconds[0];
  result.evaluate_fps = frames / seconds[1];
  result.forward_gflops = flops * result.forward_fps / 1e9;
  result.evaluate_gflops = flops * result.evaluate_fps / 1e9;
  if (side_by_side) {
    BenchEvalTimes f;
    f.forward_fps = frames / seconds[2];
    f.evaluate_fps = frames / seconds[3];
    f.forward_gflops = flops * f.forward_fps / 1e9;
    f.evaluate_gflops = flops * f.evaluate_fps / 1e9;
    result.fp32 = f;
    result.forward_speedup = result.forward_fps / f.forward_fps;
    result.evaluate_speedup = result.evaluate_fps / f.evaluate_fps;
    torch::Tensor low, full;  // [frames, J, 3]
    forward_in(options.precision, &low);
    forward_in(models::Precision::kFp32, &full);
    result.bf16_fp32_difference_mm = (low - full).norm(2, {-1}).mean().item<double>() * 1000.0;
  }

  if (options.long_frames > 0) {
    const auto long_set = random_sequence(options.long_frames, J, options.seed + 1);
    if (result.peak_reset) result.peak_reset = core::reset_peak_rss();
    const auto report = evaluate(model, long_set, eval_options);
    LIFTKIT_ASSERT(report.total_frames() == options.long_frames, "evaluate skipped frames");
    result.long_peak_rss_mb = core::proc_status_mib("VmHWM");
  }

  out << fmt::format(
      "bench eval: {} ({}), {} parameters, {} threads, device {}, TTA off, window {} frames\n",
      model_name(cfg.family(), R), fmt::join(models::describe_fields(cfg.options), " "),
      models::count_parameters(*model), at::get_num_threads(), options.device.str(),
      options.window_frames);
  out << fmt::format("  {}-frame sequence, median of {} after a warm-up{}:\n", options.frames,
                     options.repeats, side_by_side ? ", fp32 and bf16 runs interleaved" : "");
  const char* name = models::precision_name(options.precision);
  if (side_by_side) {
    out << fmt::format("    dense forward        fp32 {:9.0f} frames/s  {:7.1f} GFLOP/s\n",
                       result.fp32->forward_fps, result.fp32->forward_gflops);
  }
  out << fmt::format("    dense forward        {} {:9.0f} frames/s  {:7.1f} GFLOP/s\n", name,
                     result.forward_fps, result.forward_gflops);
  if (side_by_side) {
    out << fmt::format("    evaluate (+metrics)  fp32 {:9.0f} frames/s  {:7.1f} GFLOP/s\n",
                       result.fp32->evaluate_fps, result.fp32->evaluate_gflops);
  }
  out << fmt::format("    evaluate (+metrics)  {} {:9.0f} frames/s  {:7.1f} GFLOP/s\n", name,
                     result.evaluate_fps, result.evaluate_gflops);
  if (side_by_side) {
    out << fmt::format("  bf16 / fp32 frames/s: forward {:.2f}x, evaluate {:.2f}x\n", result.forward_speedup,
                       result.evaluate_speedup);
    out << fmt::format("  bf16 against fp32 predictions: {:.3f} mm mean per-joint distance\n",
                       result.bf16_fp32_difference_mm);
  }
  out << fmt::format("  peak memory (VmHWM{}): {:.0f} MiB for {} frames", 
                     result.peak_reset ? "" : ", cumulative: reset not permitted",
                     result.peak_rss_mb, options.frames);
  if (options.long_frames > 0)
    out << fmt::format(", {:.0f} MiB for {} frames", result.long_peak_rss_mb, options.long_frames);
  out << fmt::format(" (RSS before: {:.0f} MiB)\n", baseline_mb);
  if (!options.profile.empty())
    out << fmt::format("  profile of one more (untimed) dense forward: {} (Chrome trace)\n", options.profile);
  return result;
}

}  // namespace liftkit::eval
