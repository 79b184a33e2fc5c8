// The model table of `liftkit models` and config-path resolution (see model_table.h).
#include "train/model_table.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <vector>

#include "core/error.h"
#include "data/h36m.h"
#include "models/model.h"
#include "train/config.h"

#ifndef LIFTKIT_SOURCE_DIR
#define LIFTKIT_SOURCE_DIR ""
#endif

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;

std::vector<fs::path> config_files(const std::string& dir) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec))
    if (entry.is_regular_file() && entry.path().extension() == ".toml") files.push_back(entry.path());
  if (ec) throw Error(dir + ": cannot list the configs directory: " + ec.message());
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

std::string find_configs_dir() {
  std::vector<fs::path> candidates;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path() / "../configs");
    candidates.push_back(exe.parent_path() / "../../configs");
    candidates.push_back(exe.parent_path() / "../share/liftkit/configs");
  }
  if (std::string(LIFTKIT_SOURCE_DIR).size()) candidates.push_back(fs::path(LIFTKIT_SOURCE_DIR) / "configs");
  for (const auto& c : candidates) {
    if (fs::is_directory(c, ec) && fs::exists(c / "smoke.toml", ec))
      return fs::weakly_canonical(c, ec).string();
  }
  std::string tried;
  for (const auto& c : candidates) tried += (tried.empty() ? "" : ", ") + c.string();
  throw Error("cannot find the shipped configs directory (tried " + tried + "); pass --configs DIR");
}

std::string resolve_config_path(const std::string& name, const std::string& configs_dir) {
  std::error_code ec;
  if (fs::is_regular_file(name, ec)) return name;
  if (name.find('/') == std::string::npos && !configs_dir.empty()) {
    for (const std::string& candidate : {configs_dir + "/" + name, configs_dir + "/" + name + ".toml"})
      if (fs::is_regular_file(candidate, ec)) return candidate;
  }
  std::string known;
  if (!configs_dir.empty() && fs::is_directory(configs_dir, ec))
    for (const auto& f : config_files(configs_dir)) known += (known.empty() ? "" : ", ") + f.stem().string();
  throw UsageError(name + ": no such config file" +
                   (known.empty() ? "" : "; shipped configs: " + known));
}

void list_models(const std::string& configs_dir, std::ostream& out) {
  const auto files = config_files(configs_dir);
  if (files.empty()) throw Error(configs_dir + ": no *.toml configs");
  out << fmt::format("{:<36} {:<16} {:>6} {:>12} {:>11} {:>11}  {}\n", "config", "family", "frames",
                     "parameters", "train GFLOP", "dense GFLOP", "description");
  for (const auto& file : files) {
    const RunConfig cfg = load_config(file.string(), {});
    models::ModelConfig m = cfg.model;
    m.joints = models::joint_layout(data::h36m17_skeleton());  // what every shipped config trains on
    torch::NoGradGuard no_grad;
    models::LiftingModel model = models::make_model(m, models::Variant::Dense);
    out << fmt::format("{:<36} {:<16} {:>6} {:>12} {:>11.4f} {:>11.4f}  {}\n", file.stem().string(),
                       m.family(), model->receptive_field(), models::count_parameters(*model),
                       models::training_flops_per_frame(m) * 1e-9, models::dense_flops_per_frame(m) * 1e-9,
                       cfg.description);
    out << fmt::format("{:<36} {}\n", "", fmt::join(models::describe_fields(m.options), " "));
  }
  out << "frames: receptive field; GFLOP: forward pass per output frame (a training sample costs ~3x)\n";
}

}  // namespace liftkit::train
