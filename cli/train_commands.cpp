// `liftkit train`, `liftkit models`, `liftkit bench train` and `liftkit bench eval`: thin
// wrappers over the train library (and eval's bench_eval); option checks that can be
// CLI11 validators are, so bad options exit 2.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "data/dataset.h"
#include "core/error.h"
#include "data/h36m.h"
#include "eval/bench_eval.h"
#include "models/model.h"
#include "train/bench_train.h"
#include "train/config.h"
#include "train/model_table.h"
#include "train/job.h"
#include "train/trainer.h"

namespace liftkit::cli {
namespace {


// --subjects-train, --subjects-test, --subjects-unlabeled, --actions, --downsample, --subset: shorthands for the
// matching data.* --set overrides, so the split can be chosen without editing a config.
struct SplitShorthands {
  std::vector<std::string> subjects_train, subjects_test, subjects_unlabeled, actions;
  int downsample = 0;   // 0: not given
  double subset = 0.0;  // 0: not given

  void add_to(CLI::App* app) {
    app->add_option("--subjects-train", subjects_train, "Training subjects, e.g. S1,S5,S6,S7,S8")
        ->delimiter(',');
    app->add_option("--subjects-test", subjects_test, "Validation subjects, e.g. S9,S11")->delimiter(',');
    app->add_option("--subjects-unlabeled", subjects_unlabeled,
                    "Subjects whose 2D alone is trained on (semi-supervised, with a trajectory model), e.g. S5,S6,S7,S8")
        ->delimiter(',');
    app->add_option("--actions", actions, "Action-name prefixes to keep, e.g. Walk,Sit")->delimiter(',');
    app->add_option("--downsample", downsample, "Keep every k-th frame (1 = all)")
        ->check(CLI::Validator(
            [](std::string& text) -> std::string {
              long long k = 0;
              size_t used = 0;
              try {
                k = std::stoll(text, &used);
              } catch (const std::exception&) {
                used = 0;
              }
              if (used != text.size() || used == 0 || k < 1 || k > 1000000)
                return "must be a whole number of frames from 1 (keep every frame) to 1000000, got '" + text + "'";
              return "";
            },
            "K >= 1", "downsample"));
    app->add_option("--subset", subset, "Fraction of each training sequence, in (0, 1]")
        ->check(CLI::Validator(
            [](std::string& text) -> std::string {
              double f = 0;
              size_t used = 0;
              try {
                f = std::stod(text, &used);
              } catch (const std::exception&) {
                used = 0;
              }
              // NaN fails every comparison: test the range as "inside", not "outside".
              if (used != text.size() || used == 0 || !std::isfinite(f) || !(f > 0.0 && f <= 1.0))
                return "must be a fraction in (0, 1], e.g. 0.1 for a tenth, got '" + text + "'";
              return "";
            },
            "F in (0, 1]", "subset"));
  }
  // Appends the overrides after any --set ones, so these win.
  void append_sets(std::vector<std::string>& sets) const {
    auto list = [](const std::vector<std::string>& names) {
      std::string out = "[";
      for (size_t i = 0; i < names.size(); ++i) {
        if (names[i].find_first_of("\"\\") != std::string::npos)
          throw UsageError("'" + names[i] + "': quotes and backslashes are not allowed in names");
        out += (i ? ", \"" : "\"") + names[i] + "\"";
      }
      return out + "]";
    };
    if (!subjects_train.empty()) sets.push_back("data.subjects_train=" + list(subjects_train));
    if (!subjects_test.empty()) sets.push_back("data.subjects_test=" + list(subjects_test));
    if (!subjects_unlabeled.empty()) sets.push_back("data.subjects_unlabeled=" + list(subjects_unlabeled));
    if (!actions.empty()) sets.push_back("data.actions=" + list(actions));
    if (downsample > 0) sets.push_back("data.downsample=" + std::to_string(downsample));
    if (subset > 0) sets.push_back(fmt::format("data.subset={}", subset));
  }
};

struct TrainArgs {
  std::string config, data, out, resume, device = "cpu";
  std::vector<std::string> sets;
  SplitShorthands split;
  int64_t stop_after = -1;
  bool allow_changes = false;
  int nproc = 1;             // local ranks to launch (1: this process trains alone)
  int dist_timeout_s = 300;  // a collective waiting longer fails
  std::string dist_backend;  // "" = from the device
};

// `liftkit train`: the arguments as train::JobOptions; train::run_job does the rest.
int run_train(TrainArgs a) {
  a.split.append_sets(a.sets);
  train::JobOptions o;
  o.config = a.config;
  o.sets = a.sets;
  o.data = a.data;
  o.out = a.out;
  o.resume = a.resume;
  o.allow_changes = a.allow_changes;
  o.device = a.device;
  o.stop_after = a.stop_after;
  o.nproc = a.nproc;
  o.dist_timeout_s = a.dist_timeout_s;
  o.dist_backend = a.dist_backend;
  return train::run_job(o, std::cout, std::cerr);
}

}  // namespace

void register_train_commands(CLI::App& root, CLI::App& bench, std::vector<Command>& out) {
  // ---- liftkit train ----
  auto train_args = std::make_shared<TrainArgs>();
  CLI::App* train_app = root.add_subcommand("train", "Train a lifting model from a TOML config");
  train_app->add_option("--config", train_args->config,
                        "Run config (TOML file, or a shipped name such as videopose3d_27f)");
  input_file(train_app->add_option("--data", train_args->data,
                                    "liftkit-pose HDF5 file (default: the config's data.path, else synthetic data)"));
  output_dir(train_app->add_option("--out", train_args->out, "Run directory (default: runs/<config>-<time>)"));
  train_app->add_option("--set", train_args->sets, "Override a config key: table.key=value (repeatable)");
  train_app->add_option("--resume", train_args->resume, "Continue the run in RUN_DIR from its last.pt")
      ->check(CLI::ExistingDirectory);
  train_app->add_option("--device", train_args->device, "cpu or cuda")->capture_default_str();
  train_app->add_option("--stop-after", train_args->stop_after,
                        "Stop once this many epochs (of the schedule) are done; --resume continues")
      ->check(CLI::NonNegativeNumber);
  train_app->add_flag("--allow-changes", train_args->allow_changes,
                      "With --resume: accept data or train.* values that differ from the run's (the result "
                      "then differs from an uninterrupted run)");
  train_app->add_option("--nproc", train_args->nproc,
                        "Data-parallel training: start N processes on this machine (train.batch_size stays the "
                        "global batch; see docs/scaling.md for torchrun and Slurm)")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  train_app->add_option("--dist-timeout", train_args->dist_timeout_s,
                        "Seconds a rank waits for the others in a collective before the job fails")
      ->check(CLI::Range(1, 86400))
      ->capture_default_str();
  train_app->add_option("--dist-backend", train_args->dist_backend,
                        "Data-parallel backend: gloo or nccl (default: nccl on CUDA, gloo on the CPU)")
      ->check(CLI::IsMember({"gloo", "nccl"}));
  train_args->split.add_to(train_app);
  out.push_back(Command{train_app, [train_args] { return run_train(*train_args); }});

  // ---- liftkit models ----
  auto configs_dir = std::make_shared<std::string>();
  CLI::App* models_app = root.add_subcommand(
      "models", "List the shipped configs: family, receptive field, parameters, FLOPs");
  models_app->add_option("--configs", *configs_dir, "Configs directory (default: the shipped configs/)")
      ->check(CLI::ExistingDirectory);
  out.push_back(Command{models_app, [configs_dir] {
                          train::list_models(configs_dir->empty() ? train::find_configs_dir() : *configs_dir,
                                             std::cout);
                        }});

  // ---- liftkit bench train ----
  struct BenchTrainArgs {
    std::string config, data, device = "cpu";
    std::vector<std::string> sets;
    SplitShorthands split;
    train::BenchTrainOptions options;
  };
  auto bt = std::make_shared<BenchTrainArgs>();
  CLI::App* bench_train_app =
      bench.add_subcommand("train", "Training throughput: sampler + forward + backward + Adam per step");
  bench_train_app->add_option("--config", bt->config, "Run config (file or shipped name)")->required();
  input_file(bench_train_app->add_option("--data", bt->data, "liftkit-pose HDF5 file (default: as `train`)"));
  bench_train_app->add_option("--batches", bt->options.batches, "Timed steps")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{1000000}));
  bench_train_app->add_option("--warmup", bt->options.warmup, "Untimed steps first")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{1000000}));
  bench_train_app->add_option("--set", bt->sets, "Override a config key: table.key=value (repeatable)");
  bench_train_app->add_option("--device", bt->device, "cpu or cuda")->capture_default_str();
  output_file(bench_train_app->add_option("--profile", bt->options.profile,
                                          "Write LibTorch's op profile of the timed steps here (Chrome trace JSON)"));
  bt->split.add_to(bench_train_app);
  out.push_back(Command{bench_train_app, [bt] {
                          std::vector<std::string> sets = bt->sets;
                          bt->split.append_sets(sets);
                          const train::RunConfig cfg = train::load_named_config(bt->config, sets, bt->data);
                          train::BenchTrainOptions options = bt->options;
                          options.device = models::parse_device(bt->device);
                          std::string source;
                          const data::Dataset dataset = train::load_run_data(cfg.data, "", source);
                          train::bench_train(cfg, dataset, source, options, std::cout);
                        }});

  // ---- liftkit bench eval ----
  struct BenchEvalArgs {
    std::string config, data, device = "cpu", precision;
    std::vector<std::string> sets;
    eval::BenchEvalOptions options;
  };
  auto be = std::make_shared<BenchEvalArgs>();
  CLI::App* bench_eval_app =
      bench.add_subcommand("eval", "Evaluation throughput and memory of a config's Dense model");
  bench_eval_app->add_option("--config", be->config, "Run config (file or shipped name)")->required();
  input_file(bench_eval_app->add_option("--data", be->data,
                                        "liftkit-pose HDF5 file: only its joint count is used (default 17)"));
  bench_eval_app->add_option("--frames", be->options.frames, "Timed sequence length")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{100000000}));
  bench_eval_app->add_option("--long-frames", be->options.long_frames,
                             "Frames of the untimed peak-memory pass (0 skips it)")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, int64_t{100000000}));
  bench_eval_app->add_option("--repeats", be->options.repeats, "Timed repeats (median reported)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  output_file(bench_eval_app->add_option("--profile", be->options.profile,
                                         "Write LibTorch's op profile of one more dense forward here (Chrome trace JSON)"));
  bench_eval_app->add_option("--set", be->sets, "Override a config key: table.key=value (repeatable)");
  bench_eval_app->add_option("--device", be->device, "cpu, cuda or cuda:N")->capture_default_str();
  bench_eval_app->add_option("--precision", be->precision,
                             "fp32, or bf16 (timed beside fp32); default: the config's train.precision")
      ->check(CLI::IsMember({"fp32", "bf16"}));
  out.push_back(Command{bench_eval_app, [be] {
                          const train::RunConfig cfg = train::load_named_config(be->config, be->sets, "");
                          models::ModelConfig model = cfg.model;
                          model.joints = models::joint_layout(data::h36m17_skeleton());
                          if (!be->data.empty()) {
                            const data::Dataset dataset = data::read_dataset(be->data);
                            model = train::model_config_for(cfg, dataset);
                          }
                          eval::BenchEvalOptions options = be->options;
                          options.seed = cfg.train.seed;
                          options.device = models::parse_device(be->device);
                          options.precision = models::parse_precision(
                              be->precision.empty() ? cfg.train.precision : be->precision);
                          eval::bench_eval(model, options, std::cout);
                        }});
}

}  // namespace liftkit::cli
