// Numeric precision of the matmuls and convolutions (train.precision, eval --precision):
// "fp32" (the default) or "bf16", bfloat16 through oneDNN with fp32 master weights.
#pragma once

#include <torch/torch.h>

#include <string>

namespace liftkit::models {

enum class Precision { kFp32, kBf16 };

// "fp32" or "bf16"; anything else throws liftkit::UsageError listing both.
Precision parse_precision(const std::string& name);
const char* precision_name(Precision precision);

// For its lifetime on this thread, with kBf16: LibTorch's autocast for `device`'s type (CPU
// or CUDA) in bfloat16, so mm / addmm / matmul / linear / conv1d cast their inputs to bf16
// and return bf16; the models' hand-written kernels (fused BN + ReLU + dropout, hash
// dropout, node mixing) then read bf16 and compute in fp32. Parameters, their gradients,
// BatchNorm statistics and everything outside the guard stay fp32. kFp32 does nothing.
// Wrap the forward pass (and the loss) only: backward follows the dtypes forward recorded.
class ScopedPrecision {
 public:
  ScopedPrecision(Precision precision, torch::Device device);
  ~ScopedPrecision();
  ScopedPrecision(const ScopedPrecision&) = delete;
  ScopedPrecision& operator=(const ScopedPrecision&) = delete;

 private:
  bool active_ = false, cuda_ = false, previous_enabled_ = false;
  at::ScalarType previous_dtype_ = at::kFloat;
};

// Inside a ScopedPrecision: autocast off again for its lifetime, for the few computations
// that bf16's 8-bit mantissa spoils: attention logits and their softmax (an error of
// |logit| / 256 in every weight). Nothing when autocast is off.
class ScopedFullPrecision {
 public:
  ScopedFullPrecision();
  ~ScopedFullPrecision();
  ScopedFullPrecision(const ScopedFullPrecision&) = delete;
  ScopedFullPrecision& operator=(const ScopedFullPrecision&) = delete;

 private:
  bool cpu_, cuda_;
};

// t as float32 when it is bf16 (float and double as they are).
torch::Tensor full_precision(const torch::Tensor& t);

}  // namespace liftkit::models
