#include "train/videopose3d_import.h"

#include <fmt/format.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>

#include "core/error.h"
#include "core/paths.h"
#include "data/h36m.h"
#include "data/videopose3d_weights.h"
#include "core/process.h"
#include "train/videopose3d_checkpoint_script.h"  // generated: kVideoPose3DCheckpointScript
#include "models/model.h"
#include "train/checkpoint.h"
#include "train/config.h"

namespace liftkit::train {
namespace {

namespace fs = std::filesystem;

// Runs the embedded reader: bin -> HDF5 of the state dict. Its stderr already names the file;
// Python's warnings (torch's UserWarnings about pickles) are silenced so they are not taken for it.
void convert_with_python(const std::string& bin_path, const std::string& script, const std::string& h5_path) {
  const core::CommandResult r = core::run_command({LIFTKIT_PYTHON, "-W", "ignore", script, bin_path, h5_path});
  if (r.exit_code == 0) return;
  std::string err = r.err;
  while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
  if (err.rfind("error: ", 0) == 0) err = err.substr(7);
  throw Error(err.empty() ? fmt::format("{}: the VideoPose3D checkpoint reader (python3 with python3-torch) failed",
                                        bin_path)
                          : err);
}

}  // namespace

models::ModelConfig import_videopose3d(const std::string& bin_path, const std::string& out_path, bool causal) {
  core::require_regular_file(bin_path, "a VideoPose3D checkpoint (.bin)");  // a FIFO would block python3
  core::TempDir dir("liftkit-import");
  const std::string script = (fs::path(dir.path()) / "videopose3d_checkpoint.py").string();
  std::ofstream(script) << kVideoPose3DCheckpointScript;
  const std::string h5_path = (fs::path(dir.path()) / "weights.h5").string();
  convert_with_python(bin_path, script, h5_path);
  const data::VideoPose3DWeights w = data::read_videopose3d_weights(h5_path);

  if (w.joints_in != 17 || w.joints_out != 17)
    throw Error(fmt::format("{}: the model maps {} joints to {}; liftkit imports VideoPose3D models of "
                            "Human3.6M's 17-joint layout (the checkpoint does not record any other skeleton)",
                            bin_path, w.joints_in, w.joints_out));
  models::ModelConfig cfg;
  models::VideoPose3DOptions o;
  o.filter_widths = w.filter_widths;
  o.channels = w.channels;
  o.causal = causal;
  cfg.options = o;
  cfg.joints = models::joint_layout(data::h36m17_skeleton());
  if (auto problem = models::find_config_problem(cfg))
    throw Error(fmt::format("{}: the weights imply an invalid model: {} {}", bin_path, problem->key, problem->message));

  // Copies run.py's state dict `entry` into `model`, every tensor exactly once.
  auto fill = [&](models::LiftingModel& model, const std::map<std::string, data::FloatArray>& weights,
                  const char* entry, const std::vector<int64_t>& widths) {
    std::set<std::string> used;
    auto assign = [&](const std::string& name, torch::Tensor& target) {
      auto it = weights.find(name);
      if (it == weights.end()) {
        if (name.size() > 20 && name.substr(name.size() - 20) == ".num_batches_tracked") return;  // optional
        throw Error(fmt::format("{}: {} has no tensor '{}'", bin_path, entry, name));
      }
      if (it->second.shape != target.sizes().vec())
        throw Error(fmt::format("{}: {}['{}'] has shape [{}], expected [{}]", bin_path, entry, name,
                                fmt::join(it->second.shape, ", "), fmt::join(target.sizes().vec(), ", ")));
      torch::NoGradGuard no_grad;
      target.copy_(torch::from_blob(const_cast<float*>(it->second.values.data()), it->second.shape, torch::kFloat32));
      used.insert(name);
    };
    for (auto& p : model->named_parameters()) assign(p.key(), p.value());
    for (auto& b : model->named_buffers()) assign(b.key(), b.value());
    for (const auto& [name, array] : weights)
      if (!used.count(name))
        throw Error(fmt::format("{}: {}['{}'] has no place in a VideoPose3D model with widths [{}]", bin_path, entry,
                                name, fmt::join(widths, ", ")));
  };
  auto model = models::make_model(cfg, models::Variant::Dense);
  fill(model, w.weights, "model_pos", w.filter_widths);

  // A semi-supervised checkpoint's model_traj: the trajectory model (docs/semi-supervised.md).
  models::LiftingModel trajectory{nullptr};
  const auto& wt = w.trajectory;
  if (!wt.weights.empty()) {
    if (wt.joints_in != 17 || wt.joints_out != 1)
      throw Error(fmt::format("{}: model_traj maps {} joints to {}; expected Human3.6M's 17 to the root", bin_path,
                              wt.joints_in, wt.joints_out));
    models::ModelConfig tcfg;
    models::VideoPose3DOptions to;
    to.filter_widths = wt.filter_widths;
    to.channels = wt.channels;
    to.causal = causal;
    tcfg.options = to;
    tcfg.joints = cfg.joints;
    tcfg.joints.num_joints_out = 1;
    if (auto problem = models::find_config_problem(tcfg))
      throw Error(fmt::format("{}: model_traj's weights imply an invalid model: {} {}", bin_path, problem->key,
                              problem->message));
    trajectory = models::make_model(tcfg, models::Variant::Dense);
    const auto outer = model->geometry(), inner = trajectory->geometry();
    if (!outer.covers(inner))
      throw Error(fmt::format("{}: model_traj's receptive field ({} frames) is wider than model_pos's ({}); liftkit's "
                              "trajectory model reads the pose model's windows",
                              bin_path, trajectory->receptive_field(), model->receptive_field()));
    fill(trajectory, wt.weights, "model_traj", wt.filter_widths);
  }

  train::RunConfig run;
  run.description = fmt::format("imported from VideoPose3D checkpoint {} (epoch {}, {} serialisation)", bin_path,
                                w.epoch, w.serialisation);
  run.model = cfg;
  std::vector<torch::Tensor> parameters = model->parameters();
  if (trajectory) {
    run.train.trajectory = true;
    run.trajectory.filter_widths = wt.filter_widths;
    run.trajectory.channels = wt.channels;
    for (const auto& p : trajectory->parameters()) parameters.push_back(p);
  }
  torch::optim::Adam optimizer(parameters, torch::optim::AdamOptions(run.train.lr));
  train::TrainingState state;
  state.lr = run.train.lr;
  state.bn_momentum = run.train.bn_momentum_start;
  state.config_toml = train::config_to_toml(run);
  train::write_checkpoint(out_path, model, optimizer, state, trajectory ? &trajectory : nullptr);
  return cfg;
}

}  // namespace liftkit::train
