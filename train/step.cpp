// The training step and the config -> sampler options mapping (see step.h).
#include "train/step.h"

#include <chrono>
#include <cmath>

#include "core/error.h"
#include "models/precision.h"
#include "train/adam_step.h"
#include "train/distributed.h"
#include "train/semi_supervised.h"

namespace liftkit::train {

data::SplitOptions split_options(const RunConfig& config, bool test) {
  data::SplitOptions s;
  s.subjects = test ? config.data.subjects_test : config.data.subjects_train;
  s.action_prefixes = config.data.actions;
  s.downsample = config.data.downsample;
  s.subset = test ? 1.0 : config.data.subset;  // validation always sees whole sequences
  s.seed = config.train.seed;
  return s;
}

data::SplitOptions unlabeled_split_options(const RunConfig& config) {
  data::SplitOptions s = split_options(config, false);
  s.subjects = config.data.subjects_unlabeled;
  s.subset = 1.0;
  s.require_3d = false;
  s.read_3d = false;
  return s;
}

data::ChunkOptions unlabeled_chunk_options(const RunConfig& config, const models::LiftingModelImpl& model) {
  data::ChunkOptions c = chunk_options(config, model);
  c.seed = config.train.seed + 3087;
  return c;
}

StepExtras step_extras(const RunConfig& config, models::LiftingModel trajectory, const std::vector<int>& parents) {
  StepExtras e;
  e.trajectory = std::move(trajectory);
  e.projection = config.train.projection_loss;
  e.bone_length = config.train.bone_length_loss;
  e.linear_projection = config.train.linear_projection;
  e.parents = parents;
  return e;
}

data::ChunkOptions chunk_options(const RunConfig& config, const models::LiftingModelImpl& model) {
  data::ChunkOptions c;
  c.batch_size = config.train.batch_size;
  c.chunk_length = model.training_output_frames();
  c.pad = model.pad();
  c.causal_shift = model.causal_shift();
  c.augment_flip = config.train.augment_flip;
  c.shuffle = true;
  c.seed = config.train.seed;
  return c;
}

torch::Tensor mpjpe_loss(const torch::Tensor& predicted, const torch::Tensor& target) {
  TORCH_CHECK(predicted.dim() == 4 && predicted.size(3) == 3,
              "mpjpe_loss: predicted must be [B, T, J, 3], got ", predicted.sizes());
  TORCH_CHECK(predicted.sizes() == target.sizes(), "mpjpe_loss: predicted ", predicted.sizes(),
              " and target ", target.sizes(), " differ");
  return (predicted - target).norm(2, {-1}).mean();
}

namespace {

// The forward and loss of a step with a trajectory model and perhaps an unlabelled half.
torch::Tensor extras_loss(models::LiftingModel& model, data::Batch& batch, torch::Device device,
                          models::Precision precision, const StepExtras& extras, StepLosses& losses,
                          double& terms_ms) {
  const int64_t joints = batch.num_joints, B = batch.size, T = batch.output_frames;
  LIFTKIT_ASSERT(extras.trajectory && !batch.roots.empty(), "a trajectory model and root targets");
  auto inputs = torch::from_blob(batch.inputs.data(), {B, batch.input_frames, joints, 2});
  auto targets = torch::from_blob(batch.targets.data(), {B, T, joints, 3});
  auto roots = torch::from_blob(batch.roots.data(), {B, T, 1, 3});
  data::Batch* const u = extras.unlabeled;
  torch::Tensor cameras_u;
  if (u != nullptr) {
    LIFTKIT_ASSERT(u->input_frames == batch.input_frames && u->num_joints == joints && u->output_frames == T,
                   "the unlabelled batch has the labelled batch's window");
    auto inputs_u = torch::from_blob(u->inputs.data(), {u->size, u->input_frames, joints, 2});
    cameras_u = torch::from_blob(u->cameras.data(), {u->size, 9});
    inputs = torch::cat({inputs, inputs_u});
  }
  if (!device.is_cpu()) {
    inputs = inputs.to(device);
    targets = targets.to(device);
    roots = roots.to(device);
    if (cameras_u.defined()) cameras_u = cameras_u.to(device);
  }
  torch::Tensor pose, root;  // [B (+ B_u), T, J, 3], [B (+ B_u), T, 1, 3]
  {
    models::ScopedPrecision guard(precision, device);
    pose = model->forward(inputs);
    models::LiftingModel trajectory = extras.trajectory;  // a handle to the same module
    root = trajectory->forward(models::crop_window(inputs, model->geometry(), trajectory->geometry()));
  }
  pose = pose.to(torch::kFloat);
  root = root.to(torch::kFloat);
  const auto pose_loss = mpjpe_loss(pose.narrow(0, 0, B), targets);
  const auto root_loss = weighted_trajectory_loss(root.narrow(0, 0, B), roots);
  auto loss = pose_loss + root_loss;
  losses.pose_m = pose_loss.item<double>();
  losses.trajectory = root_loss.item<double>();
  losses.projection = losses.bone_m = std::nan("");
  if (u != nullptr && extras.unlabeled_losses) {
    if (device.is_cuda()) torch::cuda::synchronize();
    const auto start = std::chrono::steady_clock::now();
    const int64_t Bu = u->size;
    const auto pose_u = pose.narrow(0, B, Bu);
    if (extras.projection) {
      // The output frames' own 2D: input frames [past, past + T) of each window.
      const auto target_2d = inputs.narrow(0, B, Bu).narrow(1, model->geometry().past, T);
      const auto projected = project_to_2d(pose_u + root.narrow(0, B, Bu), cameras_u, extras.linear_projection);
      const auto projection = (projected - target_2d).norm(2, {-1}).mean();
      losses.projection = projection.item<double>();
      loss = loss + projection;
    }
    if (extras.bone_length) {
      const auto bone = bone_length_penalty(pose.narrow(0, 0, B), pose_u, extras.parents);
      losses.bone_m = bone.item<double>();
      loss = loss + bone;
    }
    if (device.is_cuda()) torch::cuda::synchronize();
    terms_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  }
  return loss;
}

}  // namespace

double train_step(models::LiftingModel& model, torch::optim::Adam& optimizer, data::Batch& batch,
                  torch::Device device, StepTimes* times, GradientAllReduce* gradients,
                  models::Precision precision, const StepExtras* extras, StepLosses* losses) {
  using Clock = std::chrono::steady_clock;
  auto now = [&]() {
    if (times && device.is_cuda()) torch::cuda::synchronize();
    return Clock::now();
  };
  auto ms = [](Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
  };
  LIFTKIT_ASSERT(batch.output_frames == model->training_output_frames() && !batch.targets.empty(),
                 "chunks of the model's training output frames, with 3D targets");
  const int64_t joints = batch.num_joints;
  // Pose only: inputs [B, R, J, 2] -> predicted [B, 1, J, 3]; targets root-relative, root = 0.
  torch::Tensor inputs, targets;
  if (extras == nullptr) {
    inputs = torch::from_blob(batch.inputs.data(), {batch.size, batch.input_frames, joints, 2});
    targets = torch::from_blob(batch.targets.data(), {batch.size, batch.output_frames, joints, 3});
    if (!device.is_cpu()) {
      inputs = inputs.to(device);
      targets = targets.to(device);
    }
  }
  StepLosses parts;
  double terms_ms = 0;
  const auto t0 = now();
  torch::Tensor loss;
  if (extras != nullptr) {
    loss = extras_loss(model, batch, device, precision, *extras, parts, terms_ms);
  } else {
    torch::Tensor predicted;  // [B, 1, J, 3]
    {
      // bf16: the forward's matmuls and convolutions in bfloat16 (models/precision.h); the
      // loss, the gradients the step hands on and the optimizer stay float32.
      models::ScopedPrecision guard(precision, device);
      predicted = model->forward(inputs);
    }
    loss = mpjpe_loss(predicted.to(torch::kFloat), targets);
  }
  const auto t1 = now();
  // Dropping the gradients (instead of zeroing them) saves a pass over each, and backward
  // then writes them fresh instead of accumulating.
  model->zero_grad(/*set_to_none=*/true);
  if (extras != nullptr) models::LiftingModel(extras->trajectory)->zero_grad(/*set_to_none=*/true);
  if (gradients != nullptr)
    gradients->begin(static_cast<double>(batch.size) / static_cast<double>(batch.global_size));
  loss.backward();
  if (gradients != nullptr) gradients->finish();
  const auto t2 = now();
  adam_step(optimizer);
  const auto t3 = now();
  if (times) *times = StepTimes{ms(t0, t1), ms(t1, t2), ms(t2, t3), terms_ms};
  if (extras == nullptr) parts = StepLosses{loss.item<double>(), std::nan(""), std::nan(""), std::nan("")};
  if (losses) *losses = parts;
  return parts.pose_m;
}

}  // namespace liftkit::train
