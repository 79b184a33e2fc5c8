// `liftkit eval`: score a checkpoint on Human3.6M-format data with the four protocols,
// print the published-table view, optionally write JSON and the predictions.
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <CLI/CLI.hpp>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "data/dataset.h"
#include "core/error.h"
#include "data/predictions.h"
#include "eval/evaluate.h"
#include "eval/report.h"
#include "models/precision.h"

namespace liftkit::cli {
namespace {

struct EvalArgs {
  std::string checkpoint, data, json, precision = "fp32";
  eval::EvalOptions options;
  bool no_tta = false;
  bool mpjpe_only = false;
};

void run_eval(const EvalArgs& args) {
  const auto dataset = data::read_dataset(args.data);
  eval::EvalOptions options = args.options;
  options.tta = !args.no_tta;
  options.precision = models::parse_precision(args.precision);
  options.full_metrics = !args.mpjpe_only;
  const bool save = !options.save_predictions.empty();
  std::vector<data::PredictionRecord> records;
  const auto report = eval::evaluate_checkpoint(args.checkpoint, dataset, options, args.data,
                                                save ? &records : nullptr);
  std::cout << eval::format_table(report) << std::flush;
  // A diverged model (NaN or infinite outputs) is a failed evaluation, not a result:
  // the table shows nan/inf, and nothing is written that a script could take for one.
  const auto non_finite = eval::non_finite_metrics(report);
  if (!non_finite.empty()) {
    for (const auto& line : non_finite) std::cerr << "warning: " << line << "\n";
    throw Error(args.checkpoint + ": evaluation gave " + std::to_string(non_finite.size()) +
                " non-finite metric(s): the model's predictions hold NaN or infinity" +
                (save || !args.json.empty() ? "; nothing written" : ""));
  }
  // Each output on its own: a failure (a full disk, most likely for the larger predictions
  // file) leaves nothing half-written, does not stop the other from being written, and
  // ends the command with exit 1 naming every file that could not be written.
  std::vector<std::string> failed;
  auto write = [&](const std::string& path, const std::function<void()>& writer) {
    try {
      writer();
      std::cerr << "wrote " << path << "\n";
    } catch (const Error& e) {
      std::cerr << "error: " << e.what() << "\n";
      failed.push_back(path);
    }
  };
  if (save)
    write(options.save_predictions,
          [&] { data::write_predictions(options.save_predictions, dataset.skeleton, dataset.fps, records); });
  if (!args.json.empty()) write(args.json, [&] { eval::write_json(report, args.json); });
  if (!failed.empty())
    throw Error(fmt::format("could not write {} (the errors above); the other results were written",
                            fmt::join(failed, " or ")));
}

}  // namespace

void register_eval_commands(CLI::App& root, CLI::App& /*bench*/, std::vector<Command>& out) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* app = root.add_subcommand(
      "eval", "Evaluate a checkpoint: MPJPE, P-MPJPE, N-MPJPE and MPJVE per action (mm)");
  input_file(app->add_option("--checkpoint", args->checkpoint, "Training checkpoint (.pt)")->required());
  input_file(app->add_option("--data", args->data, "liftkit-pose HDF5 dataset")->required());
  app->add_option("--subjects", args->options.subjects, "Comma-separated test subjects")
      ->delimiter(',')
      ->capture_default_str();
  app->add_option("--actions", args->options.action_prefixes,
                  "Comma-separated action-name prefixes (default: every action)")
      ->delimiter(',');
  output_file(app->add_option("--json", args->json, "Also write the results as JSON to this file"));
  output_file(app->add_option("--save-predictions", args->options.save_predictions,
                              "Write predictions and targets per subject/action to this HDF5 file"));
  app->add_flag("--no-tta", args->no_tta, "Disable test-time flip augmentation");
  app->add_flag("--mpjpe-only", args->mpjpe_only, "Skip P-MPJPE, N-MPJPE and MPJVE");
  app->add_option("--device", args->options.device, "cpu, cuda or cuda:N")->capture_default_str();
  app->add_option("--precision", args->precision,
                  "fp32, or bf16: the forward's matmuls and convolutions in bfloat16 (metrics in fp32)")
      ->check(CLI::IsMember({"fp32", "bf16"}))
      ->capture_default_str();
  app->add_option("--window-frames", args->options.window_frames,
                  "Output frames per forward pass (bounds memory; results do not depend on it)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  out.push_back({app, [args] { run_eval(*args); }});
}

}  // namespace liftkit::cli
