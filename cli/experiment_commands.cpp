// `liftkit experiment run PLAN.toml`: one command per ablation table. A thin wrapper over
// experiments::load_plan and run_plan; running it again continues where it stopped.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <tuple>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "core/atomic_file.h"
#include "experiments/compare.h"
#include "experiments/plan.h"
#include "experiments/runner.h"

namespace liftkit::cli {
namespace {

struct ExperimentArgs {
  std::string plan, data, out, device = "cpu";
  std::vector<std::string> sets;
  std::vector<int64_t> seeds;  // --seeds 1,2,3
  std::string shard;           // --shard I/N
  bool list = false;           // --list
  int nproc = 1;               // --nproc N
};

// "I/N" with 0 <= I < N.
std::pair<int, int> parse_shard(const std::string& text) {
  int i = -1, n = -1;
  char slash = 0, rest = 0;
  std::istringstream in(text);
  if (!(in >> i >> slash >> n) || slash != '/' || (in >> rest) || n < 1 || i < 0 || i >= n || n > 100000)
    throw UsageError("--shard " + text + ": expected I/N with 0 <= I < N, e.g. --shard 0/4");
  return {i, n};
}

experiments::Plan load(const ExperimentArgs& a) {
  experiments::PlanOverrides overrides;
  overrides.sets = a.sets;
  overrides.data_path = a.data;
  for (size_t i = 0; i < a.seeds.size(); ++i) {
    for (size_t j = 0; j < i; ++j)
      if (a.seeds[j] == a.seeds[i]) throw UsageError(fmt::format("--seeds lists {} twice", a.seeds[i]));
    overrides.seeds.push_back(static_cast<uint64_t>(a.seeds[i]));
  }
  return experiments::load_plan(a.plan, overrides);
}

// No time stamp in the default: the same command continues the same experiment.
std::string out_dir(const ExperimentArgs& a) {
  return a.out.empty() ? "runs/" + std::filesystem::path(a.plan).stem().string() : a.out;
}

void run_experiment(const ExperimentArgs& a) {
  const experiments::Plan plan = load(a);
  if (a.list) {
    experiments::list_plan(plan, out_dir(a), std::cout);
    return;
  }
  experiments::RunnerOptions options;
  options.out_dir = out_dir(a);
  options.device = a.device;
  options.nproc = a.nproc;
  if (!a.shard.empty()) std::tie(options.shard_index, options.shard_count) = parse_shard(a.shard);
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
  app->add_option("--shard", args->shard,
                  "Run only the runs whose index modulo N is I (I/N, e.g. 0/4: a Slurm array task); writes no tables");
  app->add_flag("--list", args->list, "List every run (row, seed, directory, state) and exit");
  app->add_option("--nproc", args->nproc,
                  "Train each run data-parallel in N processes on this machine (as liftkit train --nproc)")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  out.push_back(Command{app, [args] { run_experiment(*args); }});

  auto report_args = std::make_shared<ExperimentArgs>();
  CLI::App* report = group->add_subcommand(
      "report", "Write a plan's tables from whatever runs are finished (after --shard jobs) and list the rest");
  input_file(report->add_option("plan", report_args->plan, "Plan file (TOML)")->required());
  input_file(report->add_option("--data", report_args->data, "As given to experiment run"));
  output_dir(report->add_option("--out", report_args->out, "Experiment directory (default: runs/<plan name>)"));
  report->add_option("--set", report_args->sets, "As given to experiment run");
  report->add_option("--seeds", report_args->seeds, "As given to experiment run")->delimiter(',')->check(CLI::NonNegativeNumber);
  struct CompareArgs {
    std::string a, b, data, out;
  };
  auto compare_args = std::make_shared<CompareArgs>();
  CLI::App* compare = group->add_subcommand(
      "compare", "Paired comparison of two models on the same test sequences: B minus A per action and overall, "
                 "Student t over seeds and a paired bootstrap over sequences");
  compare->add_option("run_a", compare_args->a,
                      "A (the baseline): a run directory, an experiment row's directory (seed_<s>/ each), an "
                      "eval.json or a predictions file")
      ->required();
  compare->add_option("run_b", compare_args->b, "B: the same kinds as A")->required();
  input_file(compare->add_option("--data", compare_args->data,
                                 "liftkit-pose HDF5 file with the 3D for predictions files that have no targets"));
  output_file(compare->add_option("--out", compare_args->out, "Also write the tables to this markdown file"));
  out.push_back(Command{compare, [compare_args] {
                          const auto a = experiments::load_compare_side(compare_args->a, compare_args->data);
                          const auto b = experiments::load_compare_side(compare_args->b, compare_args->data);
                          const std::string text = experiments::compare_sides(a, b);
                          std::cout << text;
                          if (!compare_args->out.empty()) core::write_text_atomically(compare_args->out, text);
                        }});

  out.push_back(Command{report, [report_args] {
                          experiments::report_plan(load(*report_args), out_dir(*report_args), std::cout);
                        }});
}

}  // namespace liftkit::cli
