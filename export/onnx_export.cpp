#include "export/onnx_export.h"

#include <fmt/format.h>

#include <onnx/checker.h>
#include <onnx/shape_inference/implementation.h>

#include <algorithm>
#include <limits>
#include <memory>

#include "core/atomic_file.h"
#include "core/error.h"
#include "eval/evaluate.h"
#include "eval/predict.h"
#include "export/onnx_families.h"

namespace liftkit::exporting {
namespace {

const FamilyExporter* find_exporter(const std::string& family) {
  for (const auto& e : family_exporters())
    if (family == e.family) return &e;
  return nullptr;
}

// The horizontal mirror of poses [B, T, J, D] as a constant matrix on the flattened joints:
// negate x and swap left/right partners (eval::mirror_permutation), i.e. eval's TTA without
// any indexing operator.
std::string mirror(OnnxGraph& g, const std::string& x, const torch::Tensor& perm, int64_t dims) {
  const int64_t j = perm.size(0);
  torch::Tensor m = torch::zeros({j * dims, j * dims});
  auto p = perm.accessor<int64_t, 1>();
  for (int64_t dst = 0; dst < j; ++dst)
    for (int64_t d = 0; d < dims; ++d) m[p[dst] * dims + d][dst * dims + d] = d == 0 ? -1.0f : 1.0f;
  const std::string flat = g.reshape(x, {0, 0, j * dims});
  return g.reshape(g.matmul(flat, g.constant(fmt::format("mirror_{}d", dims), m)), {0, 0, j, dims});
}

std::string join_ints(const std::vector<int>& v) { return fmt::format("[{}]", fmt::join(v, ",")); }

void check_weights(const ExportSource& src) {
  for (const auto& [name, t] : src.tensors())
    if (t.is_floating_point() && !torch::isfinite(t).all().item<bool>())
      throw Error(fmt::format("cannot export: weight '{}' holds NaN or infinity (a diverged or damaged model)", name));
}

// ONNX's checker, then strict shape inference with type checks (what onnx.checker's
// full_check does), on a copy so the written file stays as built.
void check_graph(const onnx::ModelProto& model) {
  try {
    onnx::checker::check_model(model);
    onnx::ModelProto copy = model;
    onnx::shape_inference::InferShapes(copy, onnx::OpSchemaRegistry::Instance(),
                                       onnx::ShapeInferenceOptions(/*check_type=*/true, /*strict_mode=*/1));
  } catch (const std::exception& e) {
    throw Error(fmt::format("the exported graph fails ONNX's checker: {}", e.what()));
  }
}

}  // namespace

const std::vector<std::string>& allowed_ops() {
  static const std::vector<std::string> ops{"Add",     "Conv",      "Identity", "LeakyRelu", "MatMul", "Mul",
                                            "Relu",    "Reshape",   "Slice",    "Softmax",   "Transpose"};
  return ops;
}

std::vector<std::string> exportable_families() {
  std::vector<std::string> out;
  for (const auto& e : family_exporters()) out.push_back(e.family);
  return out;
}

bool is_window_family(const std::string& family) {
  return find_exporter(family) != nullptr && models::evaluated_by_window(family);
}

OnnxModel export_onnx(models::LiftingModel& model, const OnnxOptions& options, models::LiftingModel* trajectory) {
  if (options.opset < kMinOpset || options.opset > kMaxOpset)
    throw UsageError(fmt::format("--opset must be {} to {}, got {}", kMinOpset, kMaxOpset, options.opset));
  const models::ModelConfig& cfg = model->config();
  const std::string family = cfg.family();
  const FamilyExporter* exporter = find_exporter(family);
  if (!exporter)
    throw Error(fmt::format("cannot export: family '{}' has no ONNX exporter (exportable: {})", family,
                            fmt::join(exportable_families(), ", ")));
  const auto& joints = cfg.joints;
  if (options.tta && joints.num_joints_in != joints.num_joints_out)
    throw Error(fmt::format("cannot export with --tta: the model maps {} joints to {}, and the flip needs one "
                            "joint layout for both", joints.num_joints_in, joints.num_joints_out));
  const ExportSource src(model);
  check_weights(src);
  std::unique_ptr<ExportSource> traj_src;
  const FamilyExporter* traj_exporter = nullptr;
  if (trajectory != nullptr) {
    const auto& tj = (*trajectory)->config().joints;
    traj_exporter = find_exporter((*trajectory)->config().family());
    const auto outer = model->geometry(), inner = (*trajectory)->geometry();
    if (traj_exporter == nullptr || tj.num_joints_in != joints.num_joints_in || tj.num_joints_out != 1 ||
        !outer.covers(inner))
      throw Error("cannot export the trajectory model: it must be an exportable family mapping the pose model's "
                  "input joints to 1, within the pose model's window");
    traj_src = std::make_unique<ExportSource>(*trajectory);
    check_weights(*traj_src);
  }

  const models::TemporalGeometry geo = model->geometry();
  const int64_t R = geo.receptive_field(), J = joints.num_joints_in, Jo = joints.num_joints_out;
  OnnxModel out;
  out.family = family;
  out.window = models::evaluated_by_window(family);
  out.inputs.push_back(out.window ? OnnxTensor{kInputName, {-1, R, J, 2}, {"batch", "", "", ""}}
                                        : OnnxTensor{kInputName, {-1, -1, J, 2}, {"batch", "frames", "", ""}});
  out.outputs.push_back(out.window ? OnnxTensor{kOutputName, {-1, 1, Jo, 3}, {"batch", "", "", ""}}
                                         : OnnxTensor{kOutputName, {-1, -1, Jo, 3}, {"batch", "frames_out", "", ""}});
  if (trajectory != nullptr)
    out.outputs.push_back(out.window ? OnnxTensor{kRootOutputName, {-1, 1, 1, 3}, {"batch", "", "", ""}}
                                     : OnnxTensor{kRootOutputName, {-1, -1, 1, 3}, {"batch", "frames_out", "", ""}});
  auto dims_of = [](const OnnxTensor& t) {
    std::vector<Dim> d;
    for (size_t i = 0; i < t.dims.size(); ++i)
      d.push_back(t.dims[i] < 0 ? Dim{t.dim_names[i]} : Dim{t.dims[i]});
    return d;
  };

  OnnxGraph g(family, options.opset);
  const std::string x = g.input(kInputName, dims_of(out.inputs[0]));
  std::string y = exporter->emit(g, src, x);
  if (options.tta) {
    const torch::Tensor perm = eval::mirror_permutation(static_cast<int>(J), joints.joints_left, joints.joints_right,
                                                        torch::kCPU);
    const std::string flipped = mirror(g, exporter->emit(g, src, mirror(g, x, perm, 2)), perm, 3);
    y = g.mul(g.add(y, flipped), g.constant("half", torch::full({1}, 0.5f)));
  }
  g.output(y, kOutputName, dims_of(out.outputs[0]));
  if (trajectory != nullptr) {
    // The trajectory model's window inside the pose model's: the input without the frames
    // only the pose model sees (none when their receptive fields agree).
    const models::TemporalGeometry inner = (*trajectory)->geometry();
    const int64_t front = geo.past - inner.past, back = geo.future - inner.future;
    auto crop = [&](const std::string& v) {
      return front == 0 && back == 0 ? v
                                     : g.slice(v, 1, front, back == 0 ? std::numeric_limits<int64_t>::max() : -back);
    };
    g.set_key_scope("trajectory/");
    std::string root = traj_exporter->emit(g, *traj_src, crop(x));
    if (options.tta) {
      const torch::Tensor perm = eval::mirror_permutation(static_cast<int>(J), joints.joints_left,
                                                          joints.joints_right, torch::kCPU);
      const torch::Tensor root_perm = torch::zeros({1}, torch::kInt64);
      const std::string flipped =
          mirror(g, traj_exporter->emit(g, *traj_src, crop(mirror(g, x, perm, 2))), root_perm, 3);
      root = g.mul(g.add(root, flipped), g.constant("half", torch::full({1}, 0.5f)));
    }
    g.set_key_scope("");
    g.output(root, kRootOutputName, dims_of(out.outputs[1]));
  }

  out.metadata = {
      {"liftkit.family", family},
      {"liftkit.config", models::describe(cfg)},
      {"liftkit.kind", out.window ? "window" : "sequence"},
      {"liftkit.receptive_field", std::to_string(R)},
      {"liftkit.pad", std::to_string(model->pad())},
      {"liftkit.causal_shift", std::to_string(model->causal_shift())},
      {"liftkit.past_frames", std::to_string(geo.past)},
      {"liftkit.future_frames", std::to_string(geo.future)},
      {"liftkit.joints_in", std::to_string(J)},
      {"liftkit.joints_out", std::to_string(Jo)},
      {"liftkit.parents", join_ints(joints.parents)},
      {"liftkit.joints_left", join_ints(joints.joints_left)},
      {"liftkit.joints_right", join_ints(joints.joints_right)},
      {"liftkit.input_normalisation",
       "pixels (u, v) of a w x h image: x = 2u/w - 1, y = 2v/w - h/w (VideoPose3D's normalize_screen_coordinates)"},
      {"liftkit.output", "metres, root-relative, camera frame"},
      {"liftkit.tta", options.tta ? "true" : "false"},
      {"liftkit.outputs", trajectory != nullptr ? std::string(kOutputName) + "," + kRootOutputName : kOutputName},
      {"liftkit.trajectory",
       trajectory != nullptr
           ? fmt::format("{}: root_3d [batch, frames_out, 1, 3], the root joint's camera-frame position in metres "
                         "(positions_3d + root_3d: absolute positions); receptive field {}",
                         models::describe((*trajectory)->config()), (*trajectory)->receptive_field())
           : std::string("none")},
  };
  for (const auto& [k, v] : out.metadata) g.set_metadata(k, v);
  g.model().set_doc_string(fmt::format("liftkit {} model: {} -> {}", family, kInputName, kOutputName));

  out.op_types = g.op_types();
  for (const auto& op : out.op_types)
    LIFTKIT_ASSERT(std::count(allowed_ops().begin(), allowed_ops().end(), op) == 1,
                   fmt::format("the {} exporter emitted operator {}, which is not on the allow-list", family, op));
  check_graph(g.model());
  if (!g.model().SerializeToString(&out.bytes))
    throw Error(fmt::format("cannot serialise the {} ONNX graph (over protobuf's 2 GB limit?)", family));
  return out;
}

OnnxModel export_checkpoint(const std::string& checkpoint_path, const OnnxOptions& options) {
  eval::DenseModels models = eval::load_dense_models(checkpoint_path, torch::kCPU);
  try {
    torch::NoGradGuard no_grad;
    return export_onnx(models.pose, options, models.trajectory ? &models.trajectory : nullptr);
  } catch (const UsageError&) {
    throw;
  } catch (const Error& e) {
    throw Error(fmt::format("{}: {}", checkpoint_path, e.what()));
  }
}

void write_onnx(const OnnxModel& model, const std::string& path) {
  core::AtomicFile file(path);
  file.write(model.bytes.data(), model.bytes.size());
  file.commit();
}

}  // namespace liftkit::exporting
