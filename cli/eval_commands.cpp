// `liftkit eval`: score a checkpoint on Human3.6M-format data with the four protocols,
// print the published-table view, optionally write JSON and the predictions.
#include <CLI/CLI.hpp>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "data/dataset.h"
#include "eval/evaluate.h"
#include "eval/report.h"

namespace liftkit::cli {
namespace {

struct EvalArgs {
  std::string checkpoint, data, json;
  eval::EvalOptions options;
  bool no_tta = false;
  bool mpjpe_only = false;
};

void run_eval(const EvalArgs& args) {
  const auto dataset = data::read_dataset(args.data);
  eval::EvalOptions options = args.options;
  options.tta = !args.no_tta;
  options.full_metrics = !args.mpjpe_only;
  const auto report = eval::evaluate_checkpoint(args.checkpoint, dataset, options, args.data);
  std::cout << eval::format_table(report) << std::flush;
  if (!args.json.empty()) {
    eval::write_json(report, args.json);
    std::cerr << "wrote " << args.json << "\n";
  }
  if (!options.save_predictions.empty()) std::cerr << "wrote " << options.save_predictions << "\n";
}

}  // namespace

void register_eval_commands(CLI::App& root, CLI::App& /*bench*/, std::vector<Command>& out) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* app = root.add_subcommand(
      "eval", "Evaluate a checkpoint: MPJPE, P-MPJPE, N-MPJPE and MPJVE per action (mm)");
  app->add_option("--checkpoint", args->checkpoint, "Training checkpoint (.pt)")
      ->required()
      ->check(CLI::ExistingFile);
  app->add_option("--data", args->data, "liftkit-pose HDF5 dataset")
      ->required()
      ->check(CLI::ExistingFile);
  app->add_option("--subjects", args->options.subjects, "Comma-separated test subjects")
      ->delimiter(',')
      ->capture_default_str();
  app->add_option("--actions", args->options.action_prefixes,
                  "Comma-separated action-name prefixes (default: every action)")
      ->delimiter(',');
  app->add_option("--json", args->json, "Also write the results as JSON to this file");
  app->add_option("--save-predictions", args->options.save_predictions,
                  "Write predictions and targets per subject/action to this HDF5 file");
  app->add_flag("--no-tta", args->no_tta, "Disable test-time flip augmentation");
  app->add_flag("--mpjpe-only", args->mpjpe_only, "Skip P-MPJPE, N-MPJPE and MPJVE");
  app->add_option("--device", args->options.device, "cpu, cuda or cuda:N")->capture_default_str();
  app->add_option("--window-frames", args->options.window_frames,
                  "Output frames per forward pass (bounds memory; results do not depend on it)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  out.push_back({app, [args] { run_eval(*args); }});
}

}  // namespace liftkit::cli
