#include "export/bench_export.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "core/bench_stats.h"
#include "core/error.h"
#include "export/onnx_export.h"
#include "export/ort_runner.h"

namespace liftkit::exporting {
namespace {

namespace fs = std::filesystem;

double time_ms(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

BenchExportResult bench_export(models::LiftingModel& model, const BenchExportOptions& options, std::ostream& out) {
  if (options.repeats < 1 || options.frames < 1) throw UsageError("bench export: --repeats and --frames must be >= 1");
  const std::string runner = find_ort_runner(options.runner);
  model->eval();
  const auto& cfg = model->config();
  const int64_t R = model->receptive_field(), J = cfg.joints.num_joints_in;
  const bool window = is_window_family(cfg.family());
  torch::manual_seed(options.seed);
  const torch::Tensor win = torch::randn({1, R, J, 2}) * 0.3;
  // Window models take one window per output frame: the long case is `frames` windows.
  const torch::Tensor seq = window ? torch::randn({options.frames, R, J, 2}) * 0.3
                                   : torch::randn({1, options.frames + R - 1, J, 2}) * 0.3;
  const int64_t out_frames = options.frames;

  core::TempDir dir("liftkit-bench-export");
  const std::string onnx_path = (fs::path(dir.path()) / "model.onnx").string();
  {
    torch::NoGradGuard no_grad;
    write_onnx(export_onnx(model, OnnxOptions{}), onnx_path);
  }

  BenchExportResult r;
  std::vector<double> lat, seq_ms;
  torch::Tensor torch_win;
  {
    torch::InferenceMode guard;
    torch_win = model->forward(win);
    model->forward(seq);  // warm-up
    for (int i = 0; i < options.repeats; ++i) {
      lat.push_back(time_ms([&] { model->forward(win); }));
      seq_ms.push_back(time_ms([&] { model->forward(seq); }));
    }
  }
  r.torch_latency_ms = core::median(lat);
  r.torch_fps = static_cast<double>(out_frames) / (core::median(seq_ms) / 1000.0);

  const auto ort_win = run_ort(runner, onnx_path, dir.path(), {win}, options.threads);
  r.max_abs_diff_m = (ort_win.at(0) - torch_win).abs().max().item<double>();
  const auto timings = bench_ort(runner, onnx_path, dir.path(), {win, seq}, options.threads, options.repeats);
  r.ort_latency_ms = core::median(timings.at(0));
  r.ort_fps = static_cast<double>(out_frames) / (core::median(timings.at(1)) / 1000.0);

  out << fmt::format("bench export: {} (R = {}), {} thread(s), medians of {} runs\n", models::describe(cfg), R,
                     options.threads, options.repeats);
  out << fmt::format("  {:<34} {:>12} {:>14}\n", "", "LibTorch", "ONNX Runtime");
  out << fmt::format("  {:<34} {:>9.2f} ms {:>11.2f} ms\n", fmt::format("latency: 1 x {} frames", R),
                     r.torch_latency_ms, r.ort_latency_ms);
  out << fmt::format("  {:<34} {:>12.0f} {:>14.0f}\n",
                     window ? fmt::format("frames/s: {} windows", out_frames)
                            : fmt::format("frames/s: {}-frame sequence", out_frames),
                     r.torch_fps, r.ort_fps);
  out << fmt::format("  max |ORT - LibTorch| on the window: {:.2e} m\n", r.max_abs_diff_m);
  return r;
}

}  // namespace liftkit::exporting
