// Resume checks and the run facts (see resume.h), and resume_config (trainer.h).
#include "train/resume.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <vector>

#include "core/error.h"
#include "train/run_dir.h"
#include "train/toml.h"
#include "train/trainer.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;

// Size and a hash (FNV-1a, 64 bit) of the first MiB: cheap, and survives copying the file.
std::string data_fingerprint(const std::string& path) {
  if (path.empty()) return "synthetic";
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return "unreadable";
  std::ifstream in(path, std::ios::binary);
  std::vector<char> head(1 << 20);
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  uint64_t h = 0xcbf29ce484222325ULL;
  for (std::streamsize i = 0; i < in.gcount(); ++i) {
    h ^= static_cast<unsigned char>(head[static_cast<size_t>(i)]);
    h *= 0x100000001b3ULL;
  }
  return fmt::format("{} bytes, first MiB fnv1a64 {:016x}", size, h);
}

// The checkpoint's model is the config's: same family, fields and joint counts; a
// checkpoint written before joint layouts were recorded has none and matches any.
bool same_model(const models::ModelConfig& saved, const models::ModelConfig& wanted) {
  if (saved.joints.parents.empty()) {
    models::ModelConfig relaxed = wanted;
    relaxed.joints.parents.clear();
    relaxed.joints.joints_left.clear();
    relaxed.joints.joints_right.clear();
    return saved == relaxed;
  }
  return saved == wanted;
}

// The data.*, synth.* and train.* keys whose values differ between the saved config of a
// run and the one it is resumed with, as "key old -> new". train.epochs (raising it is
// supported) and train.checkpoint_every do not change results; model keys are compared by
// same_model; synth.* matter only without a data file.
std::vector<std::string> changed_keys(RunConfig saved, RunConfig wanted) {
  auto absolute = [](std::string& p) {
    if (!p.empty()) p = fs::absolute(p).lexically_normal().string();
  };
  absolute(saved.data.path);
  absolute(wanted.data.path);
  std::vector<std::string> out;
  for (const ConfigDifference& d : config_differences(saved, wanted)) {
    const bool relevant = d.key.rfind("data.", 0) == 0 || d.key.rfind("train.", 0) == 0 ||
                          (d.key.rfind("synth.", 0) == 0 && wanted.data.path.empty());
    if (!relevant || d.key == "train.epochs" || d.key == "train.checkpoint_every") continue;
    out.push_back(d.key + " " + d.before + " -> " + d.after);
  }
  return out;
}

}  // namespace

RunFacts run_facts_now(const RunConfig& config, int world) {
  RunFacts f;
  f.intra_op_threads = torch::get_num_threads();
  f.processes = world;
  f.data_fingerprint = data_fingerprint(config.data.path);
  return f;
}

void check_same_model(const std::string& last_path, const models::ModelConfig& saved,
                      const models::ModelConfig& wanted) {
  if (!same_model(saved, wanted))
    throw Error(last_path + ": the checkpoint's model (" + models::describe(saved) + ") differs from the config's (" +
                models::describe(wanted) + ")");
}

void check_resume(const std::string& last_path, const TrainingState& saved, const RunConfig& config,
                  const RunFacts& now, bool allow_changes, std::ostream& out) {
  // Resuming must train what the run trained: same data and recipe (D6 of issue 9).
  std::vector<std::string> changed =
      changed_keys(config_from_toml(parse_toml(saved.config_toml, last_path + " (saved config)")), config);
  const RunFacts& was = saved.facts;
  if (!was.data_fingerprint.empty() && was.data_fingerprint != now.data_fingerprint)
    changed.push_back("the data file's contents (" + was.data_fingerprint + " -> " + now.data_fingerprint + ")");
  if (!changed.empty()) {
    const std::string list = fmt::format("{}", fmt::join(changed, "; "));
    if (!allow_changes)
      throw UsageError(fmt::format("{}: resuming would change what this run trains on: {}; start a new "
                                   "run with --out, or pass --allow-changes to resume with them anyway",
                                   last_path, list));
    out << "warning: resuming with changes (--allow-changes): " << list << "\n";
  }
  const int64_t was_world = was.processes > 0 ? was.processes : 1;
  if (was_world != now.processes)
    out << fmt::format("warning: this run was trained with {} processes and resumes with {}: it continues "
                       "from the same global batches, but the results will not be bit-identical to an "
                       "uninterrupted run\n",
                       was_world, now.processes);
  if (was.intra_op_threads > 0 && was.intra_op_threads != now.intra_op_threads)
    out << fmt::format("warning: this run was trained with {} intra-op threads and resumes with {}: the "
                       "results will not be bit-identical to an uninterrupted run (use --threads {})\n",
                       was.intra_op_threads, now.intra_op_threads, was.intra_op_threads);
}

RunConfig resume_config(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const std::string path = run_dir + "/last.pt";
  if (!fs::exists(path)) throw Error(path + ": no checkpoint to resume from");
  CheckpointReader reader(path);
  TomlDocument doc = parse_toml(reader.state().config_toml, path + " (saved config)");
  check_checkpoint_belongs_to_run(run_dir, path, config_from_toml(doc));
  for (const auto& o : overrides) apply_toml_override(doc, o);
  return config_from_toml(doc);
}

}  // namespace liftkit::train
