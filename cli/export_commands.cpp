// `liftkit export onnx`, `liftkit export triton`, `liftkit import videopose3d` and
// `liftkit bench export`: thin wrappers over the export library.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "data/h36m.h"
#include "eval/evaluate.h"
#include "export/bench_export.h"
#include "export/onnx_export.h"
#include "export/triton_config.h"
#include "train/videopose3d_import.h"
#include "models/model.h"
#include "train/config.h"
#include "train/model_table.h"

namespace liftkit::cli {
namespace {

std::vector<exporting::TensorSpec> triton_tensors(const std::vector<exporting::OnnxTensor>& tensors) {
  std::vector<exporting::TensorSpec> out;
  for (const auto& t : tensors) out.push_back({t.name, "TYPE_FP32", t.dims});
  return out;
}

void add_opset_tta(CLI::App* app, exporting::OnnxOptions& o) {
  app->add_option("--opset", o.opset, fmt::format("ONNX opset, {} to {}", exporting::kMinOpset, exporting::kMaxOpset))
      ->capture_default_str()
      ->check(CLI::Range(exporting::kMinOpset, exporting::kMaxOpset));
  app->add_flag("--tta", o.tta, "Bake flip test-time augmentation into the graph (mirror, swap left/right, average)");
}

}  // namespace

void register_export_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out) {
  CLI::App* group = root.add_subcommand("export", "Serving: ONNX graphs and Triton model repositories");
  group->require_subcommand(1);

  // ---- liftkit export onnx ----
  struct OnnxArgs {
    std::string checkpoint, out;
    exporting::OnnxOptions options;
  };
  auto oa = std::make_shared<OnnxArgs>();
  CLI::App* onnx = group->add_subcommand("onnx", "Write a checkpoint's model as an ONNX graph");
  input_file(onnx->add_option("--checkpoint", oa->checkpoint, "liftkit checkpoint (.pt)")->required());
  output_file(onnx->add_option("--out", oa->out, "Output .onnx file (written atomically)")->required());
  add_opset_tta(onnx, oa->options);
  out.push_back({onnx, [oa] {
                   const auto m = exporting::export_checkpoint(oa->checkpoint, oa->options);
                   exporting::write_onnx(m, oa->out);
                   std::cout << fmt::format("wrote {} ({} model, opset {}{}, {:.2f} MB)\n", oa->out, m.family,
                                            oa->options.opset, oa->options.tta ? ", flip TTA" : "",
                                            static_cast<double>(m.bytes.size()) / 1e6);
                 }});

  // ---- liftkit export triton ----
  struct TritonArgs {
    std::string checkpoint, repo;
    exporting::TritonOptions triton;
    exporting::OnnxOptions options;
  };
  auto ta = std::make_shared<TritonArgs>();
  CLI::App* triton = group->add_subcommand("triton", "Add a checkpoint's model to a Triton model repository");
  input_file(triton->add_option("--checkpoint", ta->checkpoint, "liftkit checkpoint (.pt)")->required());
  output_dir(triton->add_option("--repo", ta->repo, "Triton model repository directory (created if missing)")->required());
  triton->add_option("--name", ta->triton.name, "Model name (its directory in the repository)")->required();
  triton->add_option("--instances", ta->triton.instances, "instance_group count")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{1024}));
  triton->add_option("--kind", ta->triton.kind, "instance_group kind")
      ->capture_default_str()
      ->check(CLI::IsMember({"cpu", "gpu"}));
  triton->add_option("--max-batch", ta->triton.max_batch,
                     "0: explicit batch axis; B > 0: Triton's implicit batch axis, dynamic batching up to B")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 20));
  add_opset_tta(triton, ta->options);
  out.push_back({triton, [ta] {
                   const auto m = exporting::export_checkpoint(ta->checkpoint, ta->options);
                   const auto written = exporting::write_triton_model(
                       ta->repo, ta->triton, triton_tensors(m.inputs), triton_tensors(m.outputs),
                       [&](const std::string& path) { exporting::write_onnx(m, path); });
                   std::cout << fmt::format("wrote {} (version {}){}\n", written.onnx_path, written.version,
                                            written.config_written ? " and " + written.config_path
                                                                   : "; " + written.config_path + " unchanged");
                 }});

  // ---- liftkit import videopose3d ----
  struct ImportArgs {
    std::string checkpoint, out;
    bool causal = false;
  };
  auto ia = std::make_shared<ImportArgs>();
  CLI::App* import_group = root.add_subcommand("import", "Checkpoints from other tools");
  import_group->require_subcommand(1);
  CLI::App* vp3d = import_group->add_subcommand(
      "videopose3d", "Convert a checkpoint of VideoPose3D's run.py (e.g. pretrained_h36m_cpn.bin)");
  input_file(vp3d->add_option("--checkpoint", ia->checkpoint, "VideoPose3D checkpoint (.bin, legacy or zip torch.save)")
                 ->required());
  output_file(vp3d->add_option("--out", ia->out, "liftkit checkpoint to write (.pt)")->required());
  vp3d->add_flag("--causal", ia->causal, "The model was trained with --causal (weights do not record it)");
  out.push_back({vp3d, [ia] {
                   const models::ModelConfig cfg = train::import_videopose3d(ia->checkpoint, ia->out, ia->causal);
                   std::cout << fmt::format("wrote {}: {}\n", ia->out, models::describe(cfg));
                 }});

  // ---- liftkit bench export ----
  struct BenchArgs {
    std::string config = "videopose3d_243f", checkpoint;
    exporting::BenchExportOptions options;
  };
  auto ba = std::make_shared<BenchArgs>();
  CLI::App* be = bench.add_subcommand("export", "ONNX Runtime against LibTorch: window latency and sequence frames/s");
  be->add_option("--config", ba->config, "Run config whose model is timed (file or shipped name)")->capture_default_str();
  input_file(be->add_option("--checkpoint", ba->checkpoint, "Time this checkpoint's model instead of --config's"));
  be->add_option("--frames", ba->options.frames, "Frames of the long sequence")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{10000000}));
  be->add_option("--repeats", ba->options.repeats, "Timed runs per case (median reported)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  input_file(be->add_option("--runner", ba->options.runner, "export/ort/run_onnx.js (default: $LIFTKIT_ORT_RUNNER or the source tree's)"));
  out.push_back({be, [ba] {
                   exporting::BenchExportOptions options = ba->options;
                   options.threads = at::get_num_threads();
                   models::LiftingModel model{nullptr};
                   if (!ba->checkpoint.empty()) {
                     model = eval::load_dense_model(ba->checkpoint, torch::kCPU);
                   } else {
                     const std::string path = train::resolve_config_path(ba->config, train::find_configs_dir());
                     models::ModelConfig cfg = train::load_config(path, {}).model;
                     cfg.joints = models::joint_layout(data::h36m17_skeleton());
                     torch::manual_seed(static_cast<int64_t>(options.seed));
                     model = models::make_model(cfg, models::Variant::Dense);
                   }
                   exporting::bench_export(model, options, std::cout);
                 }});
}

}  // namespace liftkit::cli
