#include "motion/infer.h"

#include <fmt/format.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "data/camera.h"
#include "data/dataset.h"
#include "core/error.h"
#include "data/h36m.h"
#include "data/keypoints_2d.h"
#include "data/predictions.h"
#include "eval/evaluate.h"
#include "eval/predict.h"
#include "motion/viewer.h"
#include "models/model.h"
#include "models/precision.h"

namespace liftkit::motion {
namespace {

struct VideoKeypoints {
  data::FloatArray pixels;  // [T, 17, 2]
  int width = 0, height = 0;
  double fps = 50;
  std::string subject = "video", action, camera = "video";
  int64_t frames_missing = 0, joints_filled = 0;
};

// By HDF5's 8-byte signature at the start of the file (where h5py and liftkit write the
// superblock), not by whether the file reads: a damaged liftkit-pose file must be reported
// as one, not parsed as AlphaPose JSON. A FIFO or directory is no HDF5 file here; the JSON
// reader then refuses it by name.
bool is_hdf5(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  std::ifstream in(path, std::ios::binary);
  char head[8] = {};
  in.read(head, sizeof head);
  return in.gcount() == 8 && std::memcmp(head, "\x89HDF\r\n\x1a\n", 8) == 0;
}

VideoKeypoints from_dataset(const InferOptions& o) {
  const data::Dataset d = data::read_dataset(o.keypoints);
  if (o.subject.empty() || o.action.empty() || o.camera.empty())
    throw UsageError(fmt::format("{} is a liftkit-pose file: pick the sequence with --subject, --action and --camera",
                                 o.keypoints));
  auto s = d.subjects.find(o.subject);
  if (s == d.subjects.end()) throw UsageError(fmt::format("{}: no subject \"{}\"", o.keypoints, o.subject));
  auto a = s->second.actions.find(o.action);
  if (a == s->second.actions.end())
    throw UsageError(fmt::format("{}: subject {} has no action \"{}\"", o.keypoints, o.subject, o.action));
  const auto& cams = a->second.cameras;
  const auto ci = std::find(cams.begin(), cams.end(), o.camera) - cams.begin();
  if (ci == static_cast<int64_t>(cams.size()))
    throw UsageError(fmt::format("{}: {} / {} has no camera \"{}\" (it has {})", o.keypoints, o.subject, o.action,
                                 o.camera, fmt::join(cams, ", ")));
  VideoKeypoints v;
  const data::FloatArray& k = a->second.keypoints_2d;  // [C, T, J, 2]
  const int64_t T = k.dim(1), J = k.dim(2);
  if (J != 17) throw Error(fmt::format("{}: {} joints; liftkit infer takes Human3.6M's 17", o.keypoints, J));
  v.pixels = data::FloatArray({T, J, 2});
  std::copy_n(k.values.begin() + ci * T * J * 2, T * J * 2, v.pixels.values.begin());
  const data::Camera& cam = s->second.cameras.at(o.camera);
  v.width = o.width > 0 ? o.width : cam.res_w;
  v.height = o.height > 0 ? o.height : cam.res_h;
  v.fps = d.fps;
  v.subject = o.subject;
  v.action = o.action;
  v.camera = o.camera;
  return v;
}

VideoKeypoints from_alphapose(const InferOptions& o) {
  if (o.width <= 0 || o.height <= 0)
    throw UsageError(fmt::format("{}: AlphaPose results do not record the image size; give --width and --height",
                                 o.keypoints));
  const data::Keypoints2D k = data::read_alphapose(o.keypoints, {o.person, o.min_confidence});
  VideoKeypoints v;
  v.pixels = k.pixels;
  v.width = o.width;
  v.height = o.height;
  v.action = std::filesystem::path(o.keypoints).stem().string();
  v.frames_missing = k.frames_missing;
  v.joints_filled = k.joints_filled;
  return v;
}

}  // namespace

InferReport infer(const InferOptions& o, std::ostream& log) {
  VideoKeypoints v = is_hdf5(o.keypoints) ? from_dataset(o) : from_alphapose(o);
  if (o.fps > 0) v.fps = o.fps;
  const int64_t T = v.pixels.dim(0);

  // The model first: a bad checkpoint fails before anything is written.
  const models::Precision precision = models::parse_precision(o.precision);
  const torch::Device device = models::parse_device(o.device);
  if (const std::string w = models::bf16_warning(precision, device); !w.empty()) log << w << "\n";
  eval::DenseModels models = eval::load_dense_models(o.checkpoint, device);
  auto& model = models.pose;
  if (model->config().joints.num_joints_in != 17 || model->config().joints.num_joints_out != 17)
    throw Error(fmt::format("{}: the model maps {} joints to {}; liftkit infer needs Human3.6M's 17", o.checkpoint,
                            model->config().joints.num_joints_in, model->config().joints.num_joints_out));
  data::FloatArray normalised = v.pixels;
  data::normalize_screen_coordinates(normalised.values.data(), static_cast<size_t>(T * 17), v.width, v.height);
  const torch::Tensor input = torch::from_blob(normalised.values.data(), {T, 17, 2}, torch::kFloat32);
  torch::Tensor pred;  // [T, 17, 3], float32 whatever the precision
  {
    models::ScopedPrecision guard(precision, device);  // the forward only, as eval --precision
    pred = eval::predict_sequence(model, input, o.tta).contiguous();
  }
  torch::Tensor root;  // [T, 1, 3] camera frame, or undefined
  if (models.trajectory) {
    models::ScopedPrecision guard(precision, device);
    root = eval::predict_sequence(models.trajectory, input, o.tta).contiguous();
  }

  data::FloatArray positions({T, 17, 3});
  std::copy_n(pred.data_ptr<float>(), T * 17 * 3, positions.values.begin());
  data::FloatArray absolute = positions;  // pose + trajectory (the BVH's input)
  InferReport report;
  report.trajectory = root.defined();
  if (report.trajectory) {
    const float* r = root.data_ptr<float>();
    for (int64_t t = 0; t < T; ++t)
      for (int64_t j = 0; j < 17; ++j)
        for (int d = 0; d < 3; ++d) absolute.values[static_cast<size_t>((t * 17 + j) * 3 + d)] += r[t * 3 + d];
    if (o.ground) report.ground = level_on_ground(absolute);
  }
  BvhSolveOptions bvh;
  bvh.fps = v.fps;
  bvh.smooth = o.smooth;
  bvh.interp = o.interp;
  bvh.units = o.units;
  report.frames = T;
  report.frames_missing = v.frames_missing;
  report.joints_filled = v.joints_filled;
  const BvhMotion motion = positions_to_bvh(absolute, PositionFrame::CameraYDown, bvh, &report.solve);

  if (!o.save_3d.empty()) {
    data::PredictionRecord r;
    r.subject = v.subject;
    r.action = v.action.empty() ? "video" : v.action;
    r.cameras = {v.camera};
    r.predictions_3d = data::FloatArray({1, T, 17, 3});
    r.predictions_3d.values = positions.values;
    if (report.trajectory) {
      r.root_3d = data::FloatArray({1, T, 1, 3});
      std::copy_n(root.data_ptr<float>(), T * 3, r.root_3d.values.begin());
    }
    data::write_predictions(o.save_3d, data::h36m17_skeleton(), v.fps, {r});
  }
  write_bvh(motion, o.out);
  if (!o.view.empty()) write_viewer(o.out, o.view);

  log << fmt::format("{} frames at {:g} fps ({} x {} pixels), {} with flip TTA\n", T, v.fps, v.width, v.height,
                     models::describe(model->config()));
  log << (report.trajectory ? "trajectory: " + models::describe(models.trajectory->config()) +
                                  ": the root follows its camera-frame path\n" + describe_ground(report.ground, o.ground)
                            : std::string("no trajectory model in the checkpoint: the root stays in place (root-relative "
                                          "poses; train with train.trajectory = true for a moving root)"))
      << "\n";
  log << fmt::format("filled by interpolation: {} frames without a detection, {} joint values in all\n",
                     report.frames_missing, report.joints_filled);
  log << fmt::format("BVH: {} frames; one-rotation fit residual: Hip median {:.2f} max {:.2f} deg, Thorax median "
                     "{:.2f} max {:.2f} deg; {} degenerate frames\n",
                     motion.frames, report.solve.hip_residual_median_deg, report.solve.hip_residual_max_deg,
                     report.solve.thorax_residual_median_deg, report.solve.thorax_residual_max_deg,
                     report.solve.degenerate_frames);
  log << "wrote " << o.out;
  if (!o.save_3d.empty()) log << ", " << o.save_3d;
  if (!o.view.empty()) log << ", " << o.view;
  log << "\n";
  return report;
}

}  // namespace liftkit::motion
