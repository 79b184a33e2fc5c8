// `liftkit eval`: score a checkpoint on Human3.6M-format data with the four protocols,
// print the published-table view, optionally write JSON and the predictions.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "eval/eval_job.h"
#include "eval/evaluate.h"
#include "models/precision.h"

namespace liftkit::cli {
namespace {

struct EvalArgs {
  std::string checkpoint, data, json, precision = "fp32";
  eval::EvalOptions options;
  bool no_tta = false;
  bool mpjpe_only = false;
};

// `liftkit eval`: the arguments as eval::EvalJob; eval::run_eval_job does the work.
void run_eval(const EvalArgs& args) {
  eval::EvalJob job;
  job.checkpoint = args.checkpoint;
  job.data = args.data;
  job.json = args.json;
  job.options = args.options;
  job.options.tta = !args.no_tta;
  job.options.precision = models::parse_precision(args.precision);
  job.options.full_metrics = !args.mpjpe_only;
  eval::run_eval_job(job, std::cout, std::cerr);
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
