// evaluate(): sequences one at a time, each in windows of window_frames outputs, so that
// memory stays bounded however long the sequences and however large the dataset.
#include "eval/evaluate.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <optional>
#include <utility>

#include "core/error.h"
#include "core/paths.h"
#include "core/zip_check.h"
#include "eval/accumulator.h"
#include "eval/predict.h"

namespace liftkit::eval {
namespace {

torch::Device model_device(models::LiftingModel& model) {
  for (const auto& p : model->parameters()) return p.device();
  for (const auto& b : model->buffers()) return b.device();
  return torch::kCPU;
}

// Restores the model's training flag however evaluation ends.
class EvalModeGuard {
 public:
  explicit EvalModeGuard(models::LiftingModel& model)
      : model_(model), was_training_(model->is_training()) {
    model_->eval();
  }
  ~EvalModeGuard() { model_->train(was_training_); }
  EvalModeGuard(const EvalModeGuard&) = delete;
  EvalModeGuard& operator=(const EvalModeGuard&) = delete;

 private:
  models::LiftingModel& model_;
  bool was_training_;
};

// Per-(subject, action) prediction buffers, cameras in the order met.
struct PendingRecord {
  std::vector<std::string> cameras;
  int64_t frames = -1;
  std::vector<float> predictions, targets;  // [C * T * J * 3]
  std::vector<float> roots, target_roots;   // [C * T * 3], with a trajectory model
};

}  // namespace

EvalReport evaluate(models::LiftingModel& model, const data::SequenceSet& set,
                    const EvalOptions& options, std::vector<data::PredictionRecord>* predictions,
                    models::LiftingModel* trajectory) {
  const auto& cfg = model->config();
  const int64_t R = model->receptive_field();
  const int J = set.num_joints;
  if (options.window_frames < 1)
    throw UsageError(fmt::format("evaluation window: expected >= 1 output frames, got {}",
                                 options.window_frames));
  if (!set.has_3d()) throw Error("evaluation needs 3D targets, but the sequences have none");
  if (cfg.joints.num_joints_in != J || cfg.joints.num_joints_out != J)
    throw Error(fmt::format("model {} maps {} to {} joints, but the data has {} joints",
                            model_name(cfg.family(), R), cfg.joints.num_joints_in,
                            cfg.joints.num_joints_out, J));
  LIFTKIT_ASSERT(R % 2 == 1, "receptive field must be odd, got " + std::to_string(R));
  if (trajectory != nullptr) {
    const auto& t = (*trajectory)->config().joints;
    if (t.num_joints_in != J || t.num_joints_out != 1)
      throw Error(fmt::format("the trajectory model maps {} to {} joints; expected {} to 1", t.num_joints_in,
                              t.num_joints_out, J));
    const auto outer = model->geometry(), inner = (*trajectory)->geometry();
    if (!outer.covers(inner))
      throw Error("the trajectory model sees more past or future frames than the pose model");
    if (set.root_3d.empty()) throw Error("trajectory evaluation needs root positions, but the sequences have none");
  }

  EvalReport report;
  report.model_name = model_name(cfg.family(), R);
  report.parameters = models::count_parameters(*model);
  report.receptive_field = R;
  report.tta = options.tta;
  report.full_metrics = options.full_metrics;
  report.trajectory = trajectory != nullptr;

  const torch::Device device = model_device(model);
  const auto perm = options.tta
                        ? mirror_permutation(J, set.joints_left, set.joints_right, device)
                        : torch::Tensor();
  const auto root_perm = options.tta ? torch::zeros({1}, torch::dtype(torch::kInt64).device(device)) : torch::Tensor();
  EvalModeGuard mode(model);
  std::optional<EvalModeGuard> trajectory_mode;
  if (trajectory != nullptr) trajectory_mode.emplace(*trajectory);
  c10::InferenceMode no_autograd;

  MetricAccumulator accumulator(options.full_metrics);
  std::map<std::pair<std::string, std::string>, PendingRecord> pending;
  std::vector<std::pair<std::string, std::string>> record_order;

  data::SequenceIterator sequences(set, model->pad(), model->causal_shift());
  data::EvalSequence seq;
  while (sequences.next(seq)) {
    const int64_t T = seq.frames;
    LIFTKIT_ASSERT(seq.sequence != nullptr && seq.targets != nullptr && T >= 1,
                   "SequenceIterator returned an empty or target-less sequence");
    LIFTKIT_ASSERT(static_cast<int64_t>(seq.inputs.size()) == (T + R - 1) * J * 2,
                   fmt::format("padded inputs of {} floats, expected (T + R - 1) * J * 2 = {}",
                               seq.inputs.size(), (T + R - 1) * J * 2));
    accumulator.begin_sequence(seq.sequence->subject, seq.sequence->action, seq.sequence->camera);
    // Views of the iterator's buffers: no copies on the CPU.
    const auto inputs = torch::from_blob(seq.inputs.data(), {T + R - 1, J, 2}, torch::kFloat32);
    const auto targets =
        torch::from_blob(const_cast<float*>(seq.targets), {T, J, 3}, torch::kFloat32);

    PendingRecord* record = nullptr;
    if (predictions != nullptr) {
      const auto key = std::make_pair(seq.sequence->subject, seq.sequence->action);
      if (!pending.count(key)) record_order.push_back(key);
      record = &pending[key];
      LIFTKIT_ASSERT(record->frames < 0 || record->frames == T,
                     "cameras of " + key.first + " / " + key.second + " differ in length");
      record->frames = T;
      record->cameras.push_back(seq.sequence->camera);
      record->targets.insert(record->targets.end(), seq.targets, seq.targets + T * J * 3);
      if (trajectory != nullptr) {
        const float* root = set.root_3d.data() + seq.sequence->offset * 3;
        record->target_roots.insert(record->target_roots.end(), root, root + T * 3);
      }
    }
    const auto target_roots =
        trajectory != nullptr
            ? torch::from_blob(const_cast<float*>(set.root_3d.data()) + seq.sequence->offset * 3, {T, 1, 3},
                               torch::kFloat32)
            : torch::Tensor();

    for (int64_t start = 0; start < T; start += options.window_frames) {
      const int64_t w = std::min(options.window_frames, T - start);
      const auto x = inputs.narrow(0, start, w + R - 1).to(device);  // [w + R - 1, J, 2]
      torch::Tensor pred;  // [w, J, 3], float32
      {
        models::ScopedPrecision guard(options.precision, device);  // the forward only
        pred = predict_window(model, x, perm);
      }
      accumulator.add(pred, targets.narrow(0, start, w));
      if (record != nullptr) {
        const auto host = pred.to(torch::kCPU, torch::kFloat32).contiguous();
        record->predictions.insert(record->predictions.end(), host.data_ptr<float>(),
                                   host.data_ptr<float>() + host.numel());
      }
      if (trajectory != nullptr) {
        torch::Tensor root;  // [w, 1, 3]
        {
          models::ScopedPrecision guard(options.precision, device);
          root = predict_window(*trajectory, models::crop_window(x, model->geometry(), (*trajectory)->geometry(), 0),
                                perm, root_perm);
        }
        accumulator.add_trajectory(pred, targets.narrow(0, start, w), root, target_roots.narrow(0, start, w));
        if (record != nullptr) {
          const auto host = root.to(torch::kCPU, torch::kFloat32).contiguous();
          record->roots.insert(record->roots.end(), host.data_ptr<float>(), host.data_ptr<float>() + host.numel());
        }
      }
    }
  }
  report.groups = accumulator.groups();
  report.sequences = accumulator.sequences();

  if (predictions != nullptr) {
    for (const auto& key : record_order) {
      auto& p = pending.at(key);
      data::PredictionRecord r;
      r.subject = key.first;
      r.action = key.second;
      r.cameras = p.cameras;
      const std::vector<int64_t> shape{static_cast<int64_t>(p.cameras.size()), p.frames, J, 3};
      r.predictions_3d.shape = shape;
      r.predictions_3d.values = std::move(p.predictions);
      r.targets_3d.shape = shape;
      r.targets_3d.values = std::move(p.targets);
      if (trajectory != nullptr) {
        const std::vector<int64_t> root_shape{static_cast<int64_t>(p.cameras.size()), p.frames, 1, 3};
        r.root_3d.shape = r.target_root_3d.shape = root_shape;
        r.root_3d.values = std::move(p.roots);
        r.target_root_3d.values = std::move(p.target_roots);
      }
      LIFTKIT_ASSERT(r.predictions_3d.numel() ==
                         static_cast<int64_t>(r.predictions_3d.values.size()),
                     "prediction buffer does not match its shape");
      predictions->push_back(std::move(r));
    }
  }
  return report;
}

EvalReport evaluate(models::LiftingModel& model, const data::Dataset& dataset,
                    const EvalOptions& options, const std::string& source,
                    std::vector<data::PredictionRecord>* predictions, models::LiftingModel* trajectory) {
  data::check_split_subjects(dataset, options.subjects, source);
  // Before any sequence is prepared, and naming the file: the per-set check below knows
  // neither the file nor that the skeleton, not one sequence, is what differs.
  const auto& joints = model->config().joints;
  const int J = dataset.skeleton.num_joints();
  if (joints.num_joints_in != J || joints.num_joints_out != J)
    throw Error(fmt::format("{}: /skeleton has {} joints, but the model ({}) maps {} to {} joints; "
                            "expected data with the joint layout the model was trained on",
                            source, J, model_name(model->config().family(), model->receptive_field()),
                            joints.num_joints_in, joints.num_joints_out));

  // One action at a time: the prepared copy (inputs, camera-frame targets) then never holds
  // more than one action's cameras, however large the dataset.
  EvalReport total;
  bool any = false;
  std::vector<data::PredictionRecord> records;
  const bool save = predictions != nullptr || !options.save_predictions.empty();
  for (const auto& subject_name : options.subjects) {
    const data::Subject& subject = dataset.subjects.at(subject_name);
    for (const auto& [action_name, action] : subject.actions) {
      if (!data::matches_action_prefix(action_name, options.action_prefixes) ||
          action.num_frames() <= 0)
        continue;
      data::SplitOptions split;
      split.subjects = {subject_name};
      split.action_names = {action_name};
      split.require_3d = true;
      const auto set = data::prepare_sequences(dataset, split, source);
      data::check_sequence_values(set, source, "test");
      const auto part = evaluate(model, set, options, save ? &records : nullptr, trajectory);
      if (!any) {
        total = part;
        any = true;
        continue;
      }
      for (const auto& [group, g] : part.groups) total.groups[group] += g;
      total.sequences.insert(total.sequences.end(), part.sequences.begin(), part.sequences.end());
    }
  }
  if (!any)
    throw Error(fmt::format("{}: no sequences to evaluate (subjects: {}; action prefixes: {})",
                            source, fmt::join(options.subjects, ", "),
                            options.action_prefixes.empty()
                                ? std::string("all")
                                : fmt::format("{}", fmt::join(options.action_prefixes, ", "))));
  if (predictions != nullptr)
    predictions->insert(predictions->end(), std::make_move_iterator(records.begin()),
                        std::make_move_iterator(records.end()));
  else if (save)
    data::write_predictions(options.save_predictions, dataset.skeleton, dataset.fps, records);
  return total;
}

namespace {

// LibTorch's reader message, without its "(Could this error message be improved? ...)" tail,
// plus what it most likely means: a zip without its central directory is a truncated or
// foreign file; a zip without constants.pkl is a Python torch.save() file, not a checkpoint
// written through torch::serialize (liftkit's).
std::string explain_archive_error(std::string what) {
  if (const size_t tail = what.find(" (Could this error message be improved?"); tail != std::string::npos)
    what.resize(tail);
  while (!what.empty() && (what.back() == ' ' || what.back() == '\n' || what.back() == '.')) what.pop_back();
  if (what.find("central directory") != std::string::npos || what.find("not a ZIP archive") != std::string::npos)
    return what + "; expected a checkpoint written by liftkit train (is the file truncated, or another kind "
                  "of file?)";
  if (what.find("constants.pkl") != std::string::npos)
    return what + "; this is a Python torch.save() file, not a liftkit checkpoint (convert a VideoPose3D "
                  "checkpoint with liftkit import videopose3d)";
  return what;
}

}  // namespace

models::LiftingModel load_dense_model(const std::string& checkpoint_path, torch::Device device) {
  return load_dense_models(checkpoint_path, device).pose;
}

DenseModels load_dense_models(const std::string& checkpoint_path, torch::Device device) {
  core::require_regular_file(checkpoint_path, "a liftkit checkpoint (.pt)");  // a FIFO would block
  core::verify_zip_archive(checkpoint_path, "a liftkit checkpoint (.pt)");    // every record
  torch::serialize::InputArchive archive;
  try {
    // Always onto the CPU first, so a checkpoint written on a GPU loads anywhere.
    archive.load_from(checkpoint_path, torch::Device(torch::kCPU));
  } catch (const c10::Error& e) {
    throw Error(checkpoint_path + ": cannot read as a LibTorch checkpoint archive: " +
                explain_archive_error(e.what_without_backtrace()));
  }
  try {
    auto load = [&](torch::serialize::InputArchive& a) {
      const auto cfg = models::read_model_config(a);
      auto model = models::make_model(cfg, models::Variant::Dense);
      models::read_model_weights(a, model);
      model->to(device);
      model->eval();
      return model;
    };
    DenseModels out;
    out.pose = load(archive);
    torch::serialize::InputArchive nested;
    if (archive.try_read(models::kTrajectoryArchive, nested)) {
      try {
        out.trajectory = load(nested);
      } catch (const Error& e) {
        std::string what = e.what();
        if (what.rfind("checkpoint: ", 0) == 0) what = what.substr(12);
        throw Error("trajectory model: " + what);
      }
    }
    return out;
  } catch (const c10::Error& e) {
    throw Error(checkpoint_path + ": checkpoint has no usable model: " +
                e.what_without_backtrace());
  } catch (const Error& e) {
    // A damaged or foreign model record is a data error (exit 1, also for what make_model
    // calls a usage error), named by the file rather than models::'s "checkpoint: ".
    std::string what = e.what();
    if (what.rfind("checkpoint: ", 0) == 0) what = what.substr(12);
    throw Error(checkpoint_path + ": " + what);
  }
}

EvalReport evaluate_checkpoint(const std::string& checkpoint_path, const data::Dataset& dataset,
                               const EvalOptions& options, const std::string& source,
                               std::vector<data::PredictionRecord>* predictions) {
  DenseModels models = load_dense_models(checkpoint_path, models::parse_device(options.device));
  auto& model = models.pose;
  const auto& joints = model->config().joints;
  const int J = dataset.skeleton.num_joints();
  if (joints.num_joints_in != J || joints.num_joints_out != J)
    throw Error(fmt::format("{}: the model maps {} to {} joints, but {} has {} joints (/skeleton); expected "
                            "data with the joint layout the model was trained on",
                            checkpoint_path, joints.num_joints_in, joints.num_joints_out, source, J));
  return evaluate(model, dataset, options, source, predictions, models.trajectory ? &models.trajectory : nullptr);
}

}  // namespace liftkit::eval
