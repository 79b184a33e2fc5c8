// The plan runner (see runner.h): per run, what its directory says is left to do (train,
// resume, evaluate or nothing), then the experiment's tables from every run's files.
#include "experiments/runner.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <filesystem>
#include <map>
#include <optional>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "eval/evaluate.h"
#include "eval/report.h"
#include "experiments/compare.h"
#include "models/model.h"
#include "train/checkpoint.h"
#include "train/launcher.h"
#include "train/trainer.h"

namespace liftkit::experiments {
namespace {

namespace fs = std::filesystem;

// The epochs a run directory holds: 0 without last.pt. Throws liftkit::UsageError when its
// last.pt was trained with another config than `wanted` (train.epochs aside: a shorter run
// may be continued) or with more epochs than `wanted` asks for.
int64_t epochs_done_in(const std::string& run_dir, const PlanJob& job) {
  const PlanRun& run = *job.row;
  const std::string last = run_dir + "/last.pt";
  if (!fs::exists(last)) return 0;
  const train::TrainingState state = train::CheckpointReader(last).state();
  const train::RunConfig saved =
      train::config_from_toml(train::parse_toml(state.config_toml, last + " (saved config)"));
  const int64_t wanted_epochs = job.config.train.epochs;
  if (state.epochs_done > wanted_epochs)
    throw UsageError(fmt::format("{}: {} epochs are done but run '{}' asks for train.epochs = {}; "
                                 "delete {} to retrain it, or choose another --out",
                                 last, state.epochs_done, run.name, wanted_epochs, run_dir));
  train::RunConfig wanted = job.config;
  wanted.train.epochs = saved.train.epochs;
  std::map<std::string, std::string> saved_keys;
  for (auto& [key, value] : flatten_config(saved)) saved_keys[key] = value;
  std::vector<std::string> differences;
  for (const auto& [key, value] : flatten_config(wanted))
    if (saved_keys[key] != value)
      differences.push_back(fmt::format("{} = {} (now {})", key, saved_keys[key], value));
  if (!differences.empty())
    throw UsageError(fmt::format("{}: run '{}' was trained with another config: {}; delete {} to retrain "
                                 "it, or choose another --out",
                                 last, run.name, fmt::join(differences, ", "), run_dir));
  return state.epochs_done;
}

// Each run's evaluation and training history, as the tables need them.
RunResult collect(const PlanJob& job, const std::string& run_dir) {
  const PlanRun& run = *job.row;
  RunResult r;
  r.name = run.name;
  r.label = run.label;
  r.config_path = run.config_path;
  r.sweep = run.sweep;
  r.seeded = job.seeded;
  r.seed = job.seed;
  read_eval_json(run_dir + "/eval.json", r);
  std::vector<double> rates;
  for (const auto& m : train::CheckpointReader(run_dir + "/last.pt").state().history) {
    r.train_mm.push_back(m.train_mpjpe_mm);
    r.val_mm.push_back(m.val_mpjpe_mm);
    r.train_seconds += m.seconds;
    rates.push_back(m.samples_per_s);
  }
  r.samples_per_s = median(rates);
  return r;
}

// The experiment's results from the runs in `done` (the others are listed on `out`).
ExperimentResults collect_results(const Plan& plan, const std::vector<PlanJob>& jobs, const std::vector<bool>& done,
                                  const std::string& out_dir) {
  ExperimentResults results;
  results.description = plan.description.empty() ? fs::path(plan.path).stem().string() : plan.description;
  results.plan_path = plan.path;
  results.subjects_test = plan.runs.front().config.data.subjects_test;
  results.epochs = plan.runs.front().config.train.epochs;
  results.seeds = plan.seeds;
  results.baseline = plan.baseline;
  bool baseline_done = false;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (!done[i]) continue;
    results.runs.push_back(collect(jobs[i], out_dir + "/" + jobs[i].dir));
    baseline_done = baseline_done || jobs[i].row->name == plan.baseline;
  }
  if (!baseline_done) results.baseline.clear();  // nothing to compare with yet
  return results;
}

// --nproc N: `liftkit train` in N local ranks of this binary, on the job's resolved config
// (written as the run's config.toml, which training writes anyway) or resuming the run.
void train_data_parallel(const PlanJob& job, const std::string& dir, int64_t done, const RunnerOptions& options,
                         std::ostream& out) {
  std::vector<std::string> argv{"liftkit", "train", "--nproc", std::to_string(options.nproc), "--device", options.device};
  if (done > 0) {
    argv.insert(argv.end(), {"--resume", dir, "--set", fmt::format("train.epochs={}", job.config.train.epochs)});
  } else {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw Error(dir + ": cannot create the run directory: " + ec.message());
    core::write_text_atomically(dir + "/config.toml", train::config_to_toml(job.config));
    argv.insert(argv.end(), {"--config", dir + "/config.toml", "--out", dir});
  }
  train::LaunchOptions launch;
  launch.nproc = options.nproc;
  launch.argv = argv;
  out.flush();
  std::ostringstream err;
  const int code = train::launch_local_ranks(launch, err);
  if (code != 0)
    throw Error(fmt::format("{}: data-parallel training ({} ranks) of run '{}' failed with exit code {}{}", dir,
                            options.nproc, job.row->name, code, err.str().empty() ? "" : ": " + err.str()));
}

}  // namespace

const char* job_state_name(JobState s) {
  switch (s) {
    case JobState::kNew: return "new";
    case JobState::kPartial: return "partial";
    case JobState::kDone: return "done";
    case JobState::kConflict: return "other config";
  }
  return "?";
}

JobState job_state(const PlanJob& job, const std::string& out_dir) {
  const std::string dir = out_dir + "/" + job.dir;
  int64_t done = 0;
  try {
    done = epochs_done_in(dir, job);
  } catch (const UsageError&) {
    return JobState::kConflict;
  }
  if (done == 0) return JobState::kNew;
  return done == job.config.train.epochs && fs::exists(dir + "/eval.json") ? JobState::kDone : JobState::kPartial;
}

void list_plan(const Plan& plan, const std::string& out_dir, std::ostream& out) {
  const std::vector<PlanJob> jobs = plan_jobs(plan);
  for (size_t i = 0; i < jobs.size(); ++i)
    out << fmt::format("{:>3}  {:<24} {:<8} {:<40} {}\n", i, jobs[i].row->name,
                       jobs[i].seeded ? fmt::format("seed {}", jobs[i].seed) : std::string("-"),
                       out_dir + "/" + jobs[i].dir, job_state_name(job_state(jobs[i], out_dir)));
}

ExperimentResults report_plan(const Plan& plan, const std::string& out_dir, std::ostream& out) {
  const std::vector<PlanJob> jobs = plan_jobs(plan);
  std::vector<bool> done;
  size_t finished = 0;
  for (const PlanJob& job : jobs) {
    const JobState s = job_state(job, out_dir);
    done.push_back(s == JobState::kDone);
    finished += s == JobState::kDone;
    if (s != JobState::kDone)
      out << fmt::format("not finished: {} ({})\n", out_dir + "/" + job.dir, job_state_name(s));
  }
  if (finished == 0) throw Error(fmt::format("{}: no run of {} is finished yet; nothing to report", out_dir, plan.path));
  ExperimentResults results = collect_results(plan, jobs, done, out_dir);
  write_results(results, out_dir);
  out << markdown_table(results, &eval::Errors::mpjpe_mm, "MPJPE (Protocol #1)");
  out << fmt::format("wrote {}/mpjpe.md, p_mpjpe.md, results.csv, results.json, loss.svg, report.html{} from {} of {} runs\n",
                     out_dir, results.baseline.empty() ? "" : ", compare.md", finished, jobs.size());
  return results;
}

ExperimentResults run_plan(const Plan& plan, const RunnerOptions& options, std::ostream& out) {
  LIFTKIT_ASSERT(!plan.runs.empty(), "a loaded plan has runs");
  if (options.out_dir.empty()) throw UsageError("experiment: no output directory given");
  const torch::Device device = models::parse_device(options.device);  // a bad name fails first
  std::error_code ec;
  fs::create_directories(options.out_dir, ec);
  if (ec) throw Error(options.out_dir + ": cannot create the experiment directory: " + ec.message());
  core::remove_stale_temp_files(options.out_dir, out);  // tables and plots of a killed run

  // Every run reads the same data (load_plan checks that data.* and synth.* agree).
  std::optional<data::Dataset> dataset;
  std::string source;
  auto data = [&]() -> const data::Dataset& {
    if (!dataset) dataset = train::load_run_data(plan.runs.front().config.data, "", source);
    return *dataset;
  };

  const std::vector<PlanJob> jobs = plan_jobs(plan);
  if (options.shard_count < 1 || options.shard_index < 0 || options.shard_index >= options.shard_count)
    throw UsageError(fmt::format("--shard {}/{}: expected I/N with 0 <= I < N", options.shard_index, options.shard_count));
  const bool sharded = options.shard_count > 1;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (sharded && static_cast<int>(i % static_cast<size_t>(options.shard_count)) != options.shard_index) continue;
    const PlanJob& job = jobs[i];
    const PlanRun& run = *job.row;
    const std::string dir = options.out_dir + "/" + job.dir;
    const std::string eval_json = dir + "/eval.json";
    const int64_t done = epochs_done_in(dir, job), epochs = job.config.train.epochs;
    const bool train = done < epochs;
    // A kill after last.pt and before best.pt (or the metrics) leaves a finished run with
    // stale files: repaired as `train --resume` would, then evaluated again.
    std::ostringstream repaired;
    if (!train) train::repair_run(dir, job.config.train, repaired);
    const bool evaluate = train || !repaired.str().empty() || !fs::exists(eval_json);
    out << fmt::format("== run {}/{} {}{} ({}): {} -> {}: {}\n", i + 1, jobs.size(), run.name,
                       job.seeded ? fmt::format(" seed {}", job.seed) : std::string(), run.label,
                       run.config_path, dir,
                       train ? (done > 0 ? fmt::format("resuming after epoch {} of {}", done, epochs)
                                         : fmt::format("training {} epoch{}", epochs, epochs == 1 ? "" : "s"))
                             : evaluate ? "trained; evaluating" : "up to date");
    out << repaired.str();
    out.flush();
    if (train) fs::remove(eval_json, ec);  // stale once the weights change; rewritten below
    if (train && options.nproc > 1) {
      train_data_parallel(job, dir, done, options, out);
    } else if (train) {
      train::TrainOptions train_options;
      train_options.run_dir = dir;
      train_options.resume = done > 0;
      train_options.device = device;
      train_options.progress = options.progress;
      train::train(job.config, data(), source, train_options, out);
    }
    if (evaluate) {
      eval::EvalOptions eval_options;
      eval_options.subjects = job.config.data.subjects_test;
      eval_options.action_prefixes = job.config.data.actions;
      eval_options.tta = true;
      eval_options.device = options.device;
      const eval::EvalReport report =
          eval::evaluate_checkpoint(dir + "/best.pt", data(), eval_options, source);
      out << eval::format_table(report);
      eval::write_json(report, eval_json);
    }
  }

  if (sharded) {
    // The tables are another process's job: shards must never write the same file.
    out << fmt::format("shard {}/{} is done; `liftkit experiment report {} --out {}` (or a run without --shard) "
                       "writes the tables from every finished run\n",
                       options.shard_index, options.shard_count, plan.path, options.out_dir);
    return ExperimentResults{};
  }
  const ExperimentResults results =
      collect_results(plan, jobs, std::vector<bool>(jobs.size(), true), options.out_dir);
  write_results(results, options.out_dir);
  out << "\n" << markdown_table(results, &eval::Errors::mpjpe_mm, "MPJPE (Protocol #1)");
  if (!plan.baseline.empty()) out << "\n" << compare_table(results);
  out << "wrote " << options.out_dir << "/mpjpe.md, p_mpjpe.md, results.csv, results.json, loss.svg, report.html"
      << (plan.baseline.empty() ? "" : ", compare.md") << "\n";
  return results;
}

}  // namespace liftkit::experiments
