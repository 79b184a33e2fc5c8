// `liftkit train`'s orchestration (see job.h): config, run directory, launch or rank, train.
#include "train/job.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <memory>
#include <thread>

#include "core/error.h"
#include "models/model.h"
#include "train/distributed.h"
#include "train/launcher.h"
#include "train/model_table.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;

// The shipped configs directory, or "" when it cannot be found (bare names then fail
// with a clear message in resolve_config_path).
std::string configs_dir_or_empty() {
  try {
    return find_configs_dir();
  } catch (const Error&) {
    return "";
  }
}

// runs/<config name>-YYYYmmdd-HHMMSS
std::string default_run_dir(const std::string& config_path) {
  const std::time_t now = std::time(nullptr);
  std::tm local{};
  localtime_r(&now, &local);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", &local);
  return "runs/" + fs::path(config_path).stem().string() + "-" + stamp;
}

// `text` as one shell word: bare when it holds only safe characters, else in single quotes.
std::string shell_quoted(const std::string& text) {
  if (!text.empty() && text.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                              "0123456789_-./+=:,@%") == std::string::npos)
    return text;
  std::string out = "'";
  for (const char c : text) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// "run directory: DIR (last.pt, best.pt, ...)": only the files that exist, and why best.pt
// is missing when it is.
std::string run_dir_line(const std::string& dir) {
  std::vector<std::string> present;
  for (const char* name : {"config.toml", "last.pt", "best.pt", "metrics.csv", "loss.svg"})
    if (fs::exists(fs::path(dir) / name)) present.push_back(name);
  std::string line = fmt::format("run directory: {} ({})", dir, fmt::join(present, ", "));
  if (!fs::exists(fs::path(dir) / "last.pt"))
    line += "; no epoch trained yet";
  else if (!fs::exists(fs::path(dir) / "best.pt"))
    line += "; no best.pt: the validation MPJPE was never finite";
  return line;
}

// --nproc N: refuses what cannot run usefully here before starting any rank (each is a
// LibTorch process, ~0.6 s to start and hundreds of MB).
void check_nproc(int nproc, const RunConfig& cfg) {
  if (std::getenv("WORLD_SIZE") != nullptr && std::string(std::getenv("WORLD_SIZE")) != "1")
    throw UsageError("--nproc: WORLD_SIZE is already set (torchrun or Slurm starts the ranks): drop --nproc");
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  if (nproc > kRanksPerCore * cores)
    throw UsageError(fmt::format("--nproc {}: more ranks than {} per core of this machine ({} core{}): use at "
                                 "most --nproc {} here (more machines: docs/scaling.md)",
                                 nproc, kRanksPerCore, cores, cores == 1 ? "" : "s", kRanksPerCore * cores));
  if (nproc > cfg.train.batch_size)
    throw UsageError(fmt::format("--nproc {}: more ranks than train.batch_size = {}: every rank needs at least "
                                 "one sample of each global batch",
                                 nproc, cfg.train.batch_size));
}

}  // namespace

RunConfig load_named_config(const std::string& config, const std::vector<std::string>& sets,
                            const std::string& data_path, std::string* resolved_path) {
  const std::string path = resolve_config_path(config, configs_dir_or_empty());
  if (resolved_path) *resolved_path = path;
  RunConfig cfg = load_config(path, sets);
  if (!data_path.empty()) cfg.data.path = data_path;
  return cfg;
}

int run_job(const JobOptions& o, std::ostream& out, std::ostream& err) {
  TrainOptions options;
  options.device = models::parse_device(o.device);
  options.stop_after_epochs = o.stop_after;
  RunConfig cfg;
  if (!o.resume.empty()) {
    if (!o.config.empty())
      throw UsageError("--resume uses the run's saved config; change keys with --set instead of --config");
    if (!o.out.empty()) throw UsageError("--resume continues in RUN_DIR itself; drop --out");
    cfg = resume_config(o.resume, o.sets);
    if (!o.data.empty()) cfg.data.path = fs::absolute(o.data).lexically_normal().string();
    options.run_dir = o.resume;
    options.resume = true;
    options.allow_changes = o.allow_changes;
  } else {
    if (o.config.empty()) throw UsageError("train: --config is required (or --resume RUN_DIR)");
    std::string path;
    cfg = load_named_config(o.config, o.sets, o.data, &path);
    // Saved absolute, so that a resume from another directory reads the same file.
    if (!cfg.data.path.empty()) cfg.data.path = fs::absolute(cfg.data.path).lexically_normal().string();
    options.run_dir = o.out.empty() ? default_run_dir(path) : o.out;
    if (o.allow_changes) throw UsageError("--allow-changes applies to --resume only");
  }
  // --nproc N: this process only launches and watches N ranks (each runs this command
  // line again, with the run directory fixed so that every rank uses the same one).
  if (o.nproc > 1 && !launched_as_rank()) {
    check_nproc(o.nproc, cfg);
    LaunchOptions launch;
    launch.nproc = o.nproc;
    launch.argv = own_command_line();
    if (o.resume.empty() && o.out.empty()) {
      launch.argv.push_back("--out");
      launch.argv.push_back(options.run_dir);
    }
    out.flush();
    return launch_local_ranks(launch, err);
  }
  const DistributedEnv env = distributed_env_from_environment();
  std::unique_ptr<ProcessGroup> group;
  if (env.world_size > 1) {
    // --device cuda means this rank's GPU: cuda:LOCAL_RANK.
    if (options.device.is_cuda() && !options.device.has_index())
      options.device = torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(env.local_rank));
    group = std::make_unique<ProcessGroup>(env, resolve_backend(o.dist_backend, options.device),
                                           std::chrono::seconds(o.dist_timeout_s), options.device);
    options.group = group.get();
    // A default run directory is named by the clock: rank 0's name is the job's.
    options.run_dir = group->broadcast_text_from_rank0(options.run_dir);
  } else if (!o.dist_backend.empty()) {
    resolve_backend(o.dist_backend, options.device);  // checks the name
  }
  std::string source;
  const data::Dataset dataset = load_run_data(cfg.data, "", source);
  const TrainResult result = train(cfg, dataset, source, options, out);
  const int code = result.stop_signal != 0 ? 128 + result.stop_signal : 0;
  if (env.rank != 0) return code;
  out << run_dir_line(options.run_dir) << "\n";
  // Stopped by SIGINT/SIGTERM (trainer.h): say how to continue; the exit code is the one
  // the shell reports for a signal (130, 143), so scripts see the run did not finish.
  if (code != 0 && fs::exists(fs::path(options.run_dir) / "last.pt"))
    out << "to continue this run: liftkit --threads " << torch::get_num_threads() << " train --resume "
        << shell_quoted(options.run_dir) << (o.nproc > 1 ? fmt::format(" --nproc {}", o.nproc) : "") << "\n";
  out.flush();
  return code;
}

}  // namespace liftkit::train
