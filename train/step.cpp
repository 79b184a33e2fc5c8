// The training step and the config -> sampler options mapping (see step.h).
#include "train/step.h"

#include <chrono>

#include "core/error.h"
#include "models/precision.h"
#include "train/adam_step.h"
#include "train/distributed.h"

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

double train_step(models::LiftingModel& model, torch::optim::Adam& optimizer, data::Batch& batch,
                  torch::Device device, StepTimes* times, GradientAllReduce* gradients,
                  models::Precision precision) {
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
  // inputs: [B, R, J, 2] -> predicted: [B, 1, J, 3]; targets root-relative, root = 0.
  auto inputs = torch::from_blob(batch.inputs.data(), {batch.size, batch.input_frames, joints, 2});
  auto targets = torch::from_blob(batch.targets.data(), {batch.size, batch.output_frames, joints, 3});
  if (!device.is_cpu()) {
    inputs = inputs.to(device);
    targets = targets.to(device);
  }
  const auto t0 = now();
  torch::Tensor predicted;  // [B, 1, J, 3]
  {
    // bf16: the forward's matmuls and convolutions in bfloat16 (models/precision.h); the
    // loss, the gradients the step hands on and the optimizer stay float32.
    models::ScopedPrecision guard(precision, device);
    predicted = model->forward(inputs);
  }
  auto loss = mpjpe_loss(predicted.to(torch::kFloat), targets);
  const auto t1 = now();
  // Dropping the gradients (instead of zeroing them) saves a pass over each, and backward
  // then writes them fresh instead of accumulating.
  model->zero_grad(/*set_to_none=*/true);
  if (gradients != nullptr)
    gradients->begin(static_cast<double>(batch.size) / static_cast<double>(batch.global_size));
  loss.backward();
  if (gradients != nullptr) gradients->finish();
  const auto t2 = now();
  adam_step(optimizer);
  const auto t3 = now();
  if (times) *times = StepTimes{ms(t0, t1), ms(t1, t2), ms(t2, t3)};
  return loss.item<double>();
}

}  // namespace liftkit::train
