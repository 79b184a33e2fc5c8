// The run directory's lock, fresh-run check and repair (see run_dir.h).
#include "train/run_dir.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "train/run_files.h"
#include "train/toml.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;

bool is_epoch_checkpoint_name(const std::string& name) {
  if (name.size() < 10 || name.rfind("epoch_", 0) != 0 || name.substr(name.size() - 3) != ".pt") return false;
  const std::string digits = name.substr(6, name.size() - 9);
  return !digits.empty() && digits.find_first_not_of("0123456789") == std::string::npos;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// The epoch a checkpoint holds, or -1 when it is missing or unreadable.
int64_t checkpoint_epochs(const std::string& path) {
  if (!fs::exists(path)) return -1;
  try {
    return CheckpointReader(path).state().epochs_done;
  } catch (const std::exception&) {
    return -1;
  }
}

}  // namespace

RunDirLock::RunDirLock(const std::string& dir) {
  fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd_ < 0) throw Error(dir + ": cannot open the run directory: " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    ::close(fd_);
    if (e == EWOULDBLOCK)
      throw Error(dir + ": another liftkit process is training in this run directory (it holds the "
                        "directory's lock); wait for it to finish or choose another --out");
    throw Error(dir + ": cannot lock the run directory: " + std::strerror(e));
  }
}

RunDirLock::~RunDirLock() { ::close(fd_); }

void check_fresh_run_dir(const std::string& dir, const std::string& config_toml) {
  std::vector<std::string> found;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name == "best.pt" || name == "metrics.csv" || name == "loss.svg" || is_epoch_checkpoint_name(name))
      found.push_back(name);
    else if (name == "config.toml" && read_text(entry.path().string()) != config_toml)
      found.push_back(name + " (another config)");
  }
  if (found.empty()) return;
  std::sort(found.begin(), found.end());
  throw UsageError(fmt::format("{} holds files of another run ({}) but no last.pt to resume from; "
                               "training here would overwrite them: choose another --out, or remove them",
                               dir, fmt::join(found, ", ")));
}

void repair_run_files(const std::string& dir, const std::string& last_path, const TrainingState& state,
                      const TrainConfig& tc, std::ostream& out) {
  if (state.history.empty()) return;
  int64_t best_epoch = 0;
  double best = std::numeric_limits<double>::infinity();
  for (const auto& m : state.history)
    if (m.val_mpjpe_mm < best) best = m.val_mpjpe_mm, best_epoch = m.epoch;
  const std::string best_path = dir + "/best.pt";
  if (best_epoch == state.epochs_done && checkpoint_epochs(best_path) != best_epoch) {
    core::publish_copy(last_path, best_path);
    out << fmt::format("repaired best.pt: epoch {} (last.pt) is the best, best.pt did not hold it\n", best_epoch);
  }
  if (tc.checkpoint_every > 0 && state.epochs_done % tc.checkpoint_every == 0) {
    const std::string name = epoch_checkpoint_name(state.epochs_done);
    if (checkpoint_epochs(dir + "/" + name) != state.epochs_done) {
      core::publish_copy(last_path, dir + "/" + name);
      out << "repaired " << name << " from last.pt\n";
    }
  }
  if (read_text(dir + "/metrics.csv") != metrics_csv(state.history)) {
    write_run_files(dir, state.history);
    out << fmt::format("repaired metrics.csv and loss.svg from last.pt's history ({} epochs)\n",
                       state.history.size());
  }
}

void check_checkpoint_belongs_to_run(const std::string& run_dir, const std::string& last_path,
                                     const RunConfig& saved) {
  const std::string toml_path = run_dir + "/config.toml";
  if (!fs::exists(toml_path)) return;
  RunConfig listed = config_from_toml(parse_toml(read_text(toml_path), toml_path));
  listed.train = saved.train;
  std::vector<std::string> keys;
  for (const ConfigDifference& d : config_differences(saved, listed))
    keys.push_back(fmt::format("{} {} in the checkpoint, {} in config.toml", d.key, d.before, d.after));
  if (!keys.empty())
    throw Error(fmt::format("{}: not this run's checkpoint: its model or data differ from {} ({}); was it copied "
                            "from another run? Resume the run it came from, or start a new one with --out",
                            last_path, toml_path, fmt::join(keys, "; ")));
}

void repair_run(const std::string& run_dir, const TrainConfig& train_config, std::ostream& out) {
  const std::string last_path = run_dir + "/last.pt";
  if (!fs::exists(last_path)) return;
  const RunDirLock lock(run_dir);
  core::remove_stale_temp_files(run_dir, out);
  const TrainingState state = CheckpointReader(last_path).state();
  // A mid-epoch last.pt: the process that wrote it repaired the epoch files when it started.
  if (state.steps_in_epoch == 0) repair_run_files(run_dir, last_path, state, train_config, out);
}

}  // namespace liftkit::train
