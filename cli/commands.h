// The CLI's subcommand table: each register_* adds its subcommands (and their options)
// and the closure that runs each; main() parses once, then runs the one that was chosen.
#pragma once

#include <functional>
#include <type_traits>
#include <utility>
#include <vector>

#include "core/paths.h"

namespace CLI {
class App;
class Option;
}

namespace liftkit::cli {

struct Command {
  // `run` returns the process's exit code, or nothing (then 0).
  template <class F>
  Command(CLI::App* leaf, F run_command) : app(leaf) {
    if constexpr (std::is_same_v<std::invoke_result_t<F&>, int>)
      run = std::move(run_command);
    else
      run = [f = std::move(run_command)]() mutable {
        f();
        return 0;
      };
  }
  CLI::App* app;             // the leaf subcommand
  std::function<int()> run;  // throws liftkit::Error / UsageError
};

// Path options by role: tag each option that names a file a command reads or writes, and
// main() checks every tagged path the user gave (core::check_path_uses) before the command
// runs, so a new command inherits the guards by tagging its options. Each returns `option`.
CLI::Option* input_file(CLI::Option* option);
CLI::Option* output_file(CLI::Option* option);
CLI::Option* output_dir(CLI::Option* option);
// The tagged paths given on the command line to `leaf` (options not given are skipped).
std::vector<core::PathUse> given_paths(const CLI::App& leaf);

// `root` is the top-level app, `bench` the `liftkit bench` group.
void register_data_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);
// `liftkit train`, `liftkit models`, `liftkit bench train`, `liftkit bench eval`.
void register_train_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);
// `liftkit eval`.
void register_eval_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);
// `liftkit experiment run`.
void register_experiment_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);
// `liftkit export onnx|triton`, `liftkit import videopose3d`, `liftkit bench export`.
void register_export_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);
// `liftkit bvh`, `liftkit infer`, `liftkit view`.
void register_motion_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out);

}  // namespace liftkit::cli
