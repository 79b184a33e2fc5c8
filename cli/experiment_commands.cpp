// `liftkit experiment run PLAN.toml`: one command per ablation table. A thin wrapper over
// experiments::load_plan and run_plan; running it again continues where it stopped.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "experiments/plan.h"
#include "experiments/runner.h"

namespace liftkit::cli {
namespace {

struct ExperimentArgs {
  std::string plan, data, out, device = "cpu";
  std::vector<std::string> sets;
  std::vector<int64_t> seeds;  // --seeds 1,2,3
};

void run_experiment(const ExperimentArgs& a) {
  experiments::PlanOverrides overrides;
  overrides.sets = a.sets;
  overrides.data_path = a.data;
  for (size_t i = 0; i < a.seeds.size(); ++i) {
    for (size_t j = 0; j < i; ++j)
      if (a.seeds[j] == a.seeds[i]) throw UsageError(fmt::format("--seeds lists {} twice", a.seeds[i]));
    overrides.seeds.push_back(static_cast<uint64_t>(a.seeds[i]));
  }
  const experiments::Plan plan = experiments::load_plan(a.plan, overrides);
  experiments::RunnerOptions options;
  // No time stamp in the default: the same command continues the same experiment.
  options.out_dir = a.out.empty() ? "runs/" + std::filesystem::path(a.plan).stem().string() : a.out;
  options.device = a.device;
  experiments::run_plan(plan, options, std::cout);
}

}  // namespace

void register_experiment_commands(CLI::App& root, CLI::App& /*bench*/, std::vector<Command>& out) {
  CLI::App* group = root.add_subcommand("experiment", "Ablation tables: train and evaluate a plan's runs");
  group->require_subcommand(1);

  auto args = std::make_shared<ExperimentArgs>();
  CLI::App* app = group->add_subcommand(
      "run", "Train and evaluate every run of a plan, then write its MPJPE / P-MPJPE tables "
             "(again: continues where it stopped)");
  input_file(app->add_option("plan", args->plan, "Plan file (TOML), e.g. experiments/table_3_3.toml")->required());
  input_file(app->add_option("--data", args->data, "liftkit-pose HDF5 file for every run (sets data.path)"));
  output_dir(app->add_option("--out", args->out, "Experiment directory (default: runs/<plan name>)"));
  app->add_option("--set", args->sets,
                  "Override a config key of every run, after the plan's: table.key=value (repeatable)");
  app->add_option("--device", args->device, "cpu, cuda or cuda:N")->capture_default_str();
  app->add_option("--seeds", args->seeds,
                  "Train every row once per seed (train.seed), in DIR/<run>/seed_<s>/, replacing the plan's seeds")
      ->delimiter(',')
      ->check(CLI::NonNegativeNumber);
  out.push_back(Command{app, [args] { run_experiment(*args); }});
}

}  // namespace liftkit::cli
