// liftkit entry point: parse the command line, set threads, dispatch to one subcommand.
// Exit codes: 0 success, 1 data/runtime error, 2 usage error.

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <iostream>
#include <string>
#include <cstdlib>
#include <filesystem>
#include <thread>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "models/memory.h"

namespace {

// The first word on the command line that is not a subcommand of the group it follows
// ("trian" in `liftkit trian`, "sinth" in `liftkit data sinth`), with that group; nullptr
// when every word names a subcommand. CLI11 answers such a word with "A subcommand is
// required", which names neither the word nor the choices.
std::pair<const CLI::App*, std::string> unknown_subcommand(const CLI::App& app, int argc,
                                                           char** argv) {
  const CLI::App* group = &app;
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (group->get_subcommands({}).empty()) break;  // a leaf: the rest is its business
    if (word.size() > 1 && word[0] == '-') {
      // An option of the group; skip its value unless it came as --opt=value.
      const std::string name = word.substr(0, word.find('='));
      const CLI::Option* option = group->get_option_no_throw(name);
      if (option && option->get_type_size() > 0 && word.find('=') == std::string::npos) ++i;
      continue;
    }
    const CLI::App* next = nullptr;
    for (const CLI::App* sub : group->get_subcommands({}))
      if (sub->check_name(word)) next = sub;
    if (!next) return {group, word};
    group = next;
  }
  return {nullptr, ""};
}

}  // namespace

int main(int argc, char** argv) {
  // Freed activation blocks stay in the heap; large tensors get huge pages (models/memory.h).
  liftkit::models::configure_cpu_memory();
  CLI::App app{"liftkit: train, evaluate and export 3D human pose lifting models"};
  app.require_subcommand(1);
  app.set_help_all_flag("--help-all", "Show help for every subcommand");
  // A data-parallel rank (--nproc, torchrun) shares the cores with LOCAL_WORLD_SIZE - 1 others.
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  if (const char* local = std::getenv("LOCAL_WORLD_SIZE"); local != nullptr && std::atoi(local) > 1)
    threads = std::max(1, threads / std::atoi(local));
  app.add_option("--threads", threads,
                 "LibTorch intra-op threads (default: all cores; each of N data-parallel ranks on a machine: 1/N)")
      ->check(CLI::Range(1, 1024));

  CLI::App* bench = app.add_subcommand("bench", "Benchmarks: throughput and memory");
  bench->require_subcommand(1);

  std::vector<liftkit::cli::Command> commands;
  liftkit::cli::register_data_commands(app, *bench, commands);
  liftkit::cli::register_train_commands(app, *bench, commands);
  liftkit::cli::register_eval_commands(app, *bench, commands);
  liftkit::cli::register_experiment_commands(app, *bench, commands);
  liftkit::cli::register_export_commands(app, *bench, commands);
  liftkit::cli::register_motion_commands(app, *bench, commands);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    if (const auto [group, word] = unknown_subcommand(app, argc, argv); group) {
      std::vector<std::string> names;
      for (const CLI::App* sub : group->get_subcommands({})) names.push_back(sub->get_name());
      const std::string where = group == &app ? "liftkit" : "liftkit " + group->get_name();
      std::cerr << "error: unknown command '" << word << "' for " << where
                << "; valid commands: " << fmt::format("{}", fmt::join(names, ", ")) << "\n"
                << "Run with --help for more information.\n";
      return 2;
    }
    std::cerr << "error: " << e.what() << "\nRun with --help for more information.\n";
    return 2;
  }

  at::set_num_threads(threads);
  try {
    for (const auto& command : commands) {
      if (command.app->parsed()) {
        const auto paths = liftkit::cli::given_paths(*command.app);
        liftkit::core::check_path_uses(paths);
        // Each output file's temporaries left by killed processes ("<name>.tmp-<pid>").
        for (const auto& use : paths)
          if (use.role == liftkit::core::PathRole::OutputFile) {
            const std::filesystem::path p(use.path);
            liftkit::core::remove_stale_temp_files(p.parent_path().string(), std::cerr, p.filename().string());
          }
        const int code = command.run();
        std::cout.flush();
        return code;
      }
    }
    std::cerr << "error: no command given; see liftkit --help\n";
    return 2;
  } catch (const liftkit::UsageError& e) {
    // Every rank of a --nproc job checks the same command line and config: rank 0 reports.
    const char* rank = std::getenv("RANK");
    const bool quiet = std::getenv("LIFTKIT_LAUNCHER_PID") != nullptr && rank != nullptr && std::string(rank) != "0";
    if (!quiet) std::cerr << "error: " << e.what() << "\n";
    return 2;
  } catch (const liftkit::Error& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  } catch (const c10::Error& e) {
    // LibTorch's own message without its 20-line C++ backtrace. liftkit checks its inputs
    // before LibTorch sees them, so reaching this is a bug (or a LibTorch limit) to report.
    std::string message = e.what_without_backtrace();
    if (const size_t end = message.find('\n'); end != std::string::npos) message.resize(end);
    std::cerr << "error: LibTorch failed: " << message
              << "\n(liftkit should have refused this input with a clearer message: please report "
                 "the command line)\n";
    return 1;
  } catch (const std::bad_alloc&) {
    std::cerr << "error: out of memory (a request larger than this machine's memory); lower the "
                 "batch size, the model size or the sequence length\n";
    return 1;
  } catch (const liftkit::InternalError& e) {
    std::cerr << "error: " << e.what() << " (a bug in liftkit: please report it)\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
}
