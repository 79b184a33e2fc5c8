// The lifting-model contract shared by every family, the family table and checkpoints.
// forward([B, T, J, 2]) -> [B, T - R + 1, J, 3], R = receptive_field().
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace liftkit::models {

// Hyper-parameters of one model; everything else (receptive field, padding, parameter
// count, FLOPs) is derived from these.
struct ModelConfig {
  std::string family = "videopose3d";    // key into the family table
  std::vector<int64_t> filter_widths{3, 3, 3};  // receptive field = product (27 here)
  int64_t channels = 1024;
  double dropout = 0.25;
  bool causal = false;
  int64_t num_joints_in = 17;
  int64_t num_joints_out = 17;
};

// Which structure to build: Dense runs sequences of any length (evaluation); Training is
// the strided single-frame variant with identical parameter names and shapes.
enum class Variant { Dense, Training };

class LiftingModelImpl : public torch::nn::Module {
 public:
  // x: [B, T, J_in, 2] normalised screen coordinates -> [B, T - R + 1, J_out, 3] metres.
  virtual torch::Tensor forward(torch::Tensor x) = 0;
  virtual int64_t receptive_field() const = 0;
  virtual void set_bn_momentum(double momentum) = 0;
  virtual const ModelConfig& config() const = 0;
  int64_t pad() const { return (receptive_field() - 1) / 2; }
  int64_t causal_shift() const { return config().causal ? pad() : 0; }
};
TORCH_MODULE(LiftingModel);

// One invalid field of a ModelConfig; `key` is its name in a config's [model] table.
struct ConfigProblem {
  std::string key;      // e.g. "filter_widths"
  std::string message;  // e.g. "must be odd and >= 1 ...; got filter_widths[1] = 4"
};

// The first problem with cfg under its family's rules (an unknown family included), or
// nullopt. The one definition of a valid config: make_model throws it, and the config
// loader reports it at the key's file:line.
std::optional<ConfigProblem> find_config_problem(const ModelConfig& cfg);

// Throws liftkit::UsageError("model config: <key> <message>").
[[noreturn]] void raise_config_problem(const ConfigProblem& problem);

// Builds a model of cfg.family; an unknown family throws liftkit::UsageError listing the
// known ones. Validates cfg (e.g. odd filter widths, channels > 0).
LiftingModel make_model(const ModelConfig& cfg, Variant variant);

// Names of the families in the table, in order.
std::vector<std::string> model_families();

int64_t count_parameters(const torch::nn::Module& module);

// "cpu", "cuda" or "cuda:N" (the --device option); CUDA only when this LibTorch build has a
// usable device. Throws liftkit::UsageError otherwise.
torch::Device parse_device(const std::string& name);

// Analytic multiply-add count x2 of one output frame's forward pass for the Training
// variant (a training sample costs ~3x this: forward + backward).
double training_flops_per_frame(const ModelConfig& cfg);
// Same for the Dense variant on a long sequence (per output frame, amortised).
double dense_flops_per_frame(const ModelConfig& cfg);

// Checkpoint helpers: the model's weights and its ModelConfig under "model/..." keys of
// an archive, so any variant of the same config can be rebuilt from a checkpoint.
void write_model(torch::serialize::OutputArchive& archive, LiftingModel& model);
ModelConfig read_model_config(torch::serialize::InputArchive& archive);
void read_model_weights(torch::serialize::InputArchive& archive, LiftingModel& model);

}  // namespace liftkit::models
