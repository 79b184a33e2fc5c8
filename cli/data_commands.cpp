// `liftkit data inspect|synth|cameras` and `liftkit bench data`: thin wrappers over the
// data library; every check that can be a CLI11 validator is one, so bad options exit 2.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <limits>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "cli/commands.h"
#include "data/bench_data.h"
#include "data/dataset.h"
#include "core/error.h"
#include "core/paths.h"
#include "data/h36m.h"
#include "data/reports.h"
#include "data/synth.h"

namespace liftkit::cli {
namespace {

namespace fs = std::filesystem;

// "1.2 MB": decimal megabytes, as file managers show them.
std::string file_size_string(const std::string& path) {
  std::error_code ec;
  const auto bytes = fs::file_size(path, ec);
  if (ec) return "size unknown";
  return fmt::format("{:.1f} MB", static_cast<double>(bytes) / 1e6);
}

// CLI11 checks that state their bounds as a person would: CLI::PositiveNumber and
// CLI::Range over int64 print the type's limits ("0.000000 to 1797...", 309 digits).
CLI::Validator integer_at_least(int64_t low) {
  return CLI::Validator(
      [low](std::string& text) -> std::string {
        int64_t v = 0;
        if (!CLI::detail::lexical_cast(text, v)) return "expected an integer, got '" + text + "'";
        if (v < low) return fmt::format("must be >= {}, got {}", low, text);
        return "";
      },
      fmt::format("INT >= {}", low));
}

// A finite number > low (`strict`) or >= low.
CLI::Validator number_above(double low, bool strict) {
  const char* op = strict ? ">" : ">=";
  return CLI::Validator(
      [low, strict, op](std::string& text) -> std::string {
        double v = 0;
        if (!CLI::detail::lexical_cast(text, v)) return "expected a number, got '" + text + "'";
        if (!std::isfinite(v) || (strict ? v <= low : v < low))
          return fmt::format("must be a finite number {} {}, got {}", op, low, text);
        return "";
      },
      fmt::format("NUMBER {} {}", op, low));
}

// An unsigned 64-bit seed: CLI11 would wrap "-1" to 18446744073709551615.
const CLI::Validator kSeed(
    [](std::string& text) -> std::string {
      const size_t first = text.find_first_not_of(" \t");
      if (first != std::string::npos && text[first] == '-')
        return fmt::format("must be >= 0 (an integer from 0 to {}), got {}",
                           std::numeric_limits<uint64_t>::max(), text);
      uint64_t v = 0;
      if (!CLI::detail::lexical_cast(text, v))
        return fmt::format("expected an integer from 0 to {}, got '{}'",
                           std::numeric_limits<uint64_t>::max(), text);
      return "";
    },
    "UINT");

const CLI::Validator kPositiveInt64 = integer_at_least(1);

}  // namespace

void register_data_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out) {
  CLI::App* data_app = root.add_subcommand("data", "Datasets: inspect, synthesize, cameras");
  data_app->require_subcommand(1);
  const std::vector<std::string> known_subjects = data::h36m_subjects();

  {  // data inspect FILE
    auto path = std::make_shared<std::string>();
    CLI::App* app = data_app->add_subcommand("inspect", "Validate a liftkit-pose file and summarize it");
    // No CLI::ExistingFile: a missing dataset is a data error (exit 1), reported by the reader.
    app->add_option("file", *path, "liftkit-pose HDF5 file")->required();
    out.push_back({app, [path] {
                     const data::Dataset dataset = data::read_dataset(*path);
                     std::cout << data::summarize(dataset, *path);
                   }});
  }

  {  // data synth --out FILE
    struct Options {
      std::string out;
      data::SynthOptions synth;
    };
    auto opt = std::make_shared<Options>();
    CLI::App* app = data_app->add_subcommand(
        "synth", "Write procedural Human3.6M-format data (real cameras, synthetic motion)");
    output_file(app->add_option("--out", opt->out, "output liftkit-pose HDF5 file")->required());
    app->add_option("--subjects", opt->synth.subjects, "comma-separated subjects (default: all 7)")
        ->delimiter(',')
        ->check(CLI::IsMember(known_subjects));
    app->add_option("--frames", opt->synth.frames, "frames per action sequence")
        ->check(kPositiveInt64)
        ->capture_default_str();
    app->add_option("--seed", opt->synth.seed, "random seed")->check(kSeed)->capture_default_str();
    app->add_option("--noise-px", opt->synth.noise_px, "std of 2D pixel noise (> 0 adds outliers)")
        ->check(number_above(0, /*strict=*/false))
        ->capture_default_str();
    app->add_option("--fps", opt->synth.fps, "frame rate, frames per second")
        ->check(number_above(0, /*strict=*/true))
        ->capture_default_str();
    out.push_back({app, [opt] {
                     // write_dataset cleans up after itself, but a missing directory deserves a plain message.
                     if (const auto dir = core::missing_parent_directory(opt->out))
                       throw Error(fmt::format("{}: cannot write: directory {} does not exist", opt->out, *dir));
                     const data::Dataset dataset = data::synthesize(opt->synth);
                     data::write_dataset(dataset, opt->out);
                     std::cout << fmt::format("wrote {}: {}, {} fps, {}\n", opt->out,
                                              data::dataset_counts(dataset), dataset.fps,
                                              file_size_string(opt->out));
                   }});
  }

  {  // data cameras [--subject S] [--json]
    struct Options {
      std::string subject;
      bool json = false;
    };
    auto opt = std::make_shared<Options>();
    CLI::App* app = data_app->add_subcommand(
        "cameras", "Print the built-in Human3.6M camera parameters (translation in metres)");
    app->add_option("--subject", opt->subject, "only this subject (default: all)")
        ->check(CLI::IsMember(known_subjects));
    app->add_flag("--json", opt->json, "JSON: {subject: [camera, ...]}");
    out.push_back({app, [opt, known_subjects] {
                     data::write_cameras(opt->subject.empty() ? known_subjects
                                                              : std::vector<std::string>{opt->subject},
                                         opt->json, std::cout);
                   }});
  }

  {  // bench data [--data FILE]
    struct Options {
      std::string data;
      data::BenchDataOptions bench;
    };
    auto opt = std::make_shared<Options>();
    CLI::App* app = bench.add_subcommand("data", "Throughput of training-batch assembly");
    input_file(app->add_option("--data", opt->data,
                               "liftkit-pose file with 3D (default: synthetic, 7 subjects, 600 frames, seed 1)"));
    app->add_option("--batches", opt->bench.batches, "timed batches per repeat")
        ->check(kPositiveInt64)
        ->capture_default_str();
    app->add_option("--batch-size", opt->bench.batch_size, "chunks per batch")
        ->check(kPositiveInt64)
        ->capture_default_str();
    out.push_back({app, [opt] {
                     data::Dataset dataset;
                     if (opt->data.empty()) {
                       data::SynthOptions synth;  // all subjects
                       synth.frames = 600;
                       synth.seed = 1;
                       dataset = data::synthesize(synth);
                       std::cout << "data: synthetic, " << data::dataset_counts(dataset) << "\n";
                     } else {
                       dataset = data::read_dataset(opt->data);
                       std::cout << "data: " << opt->data << ", " << data::dataset_counts(dataset) << "\n";
                     }
                     data::bench_data(dataset, opt->bench, std::cout);
                   }});
  }
}

}  // namespace liftkit::cli
