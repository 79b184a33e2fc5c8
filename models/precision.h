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

// Whether oneDNN has fast bf16 matmul kernels on this CPU: AVX-512 BF16, or at least
// AVX-512 BW + VL + DQ (where it emulates bf16 with a small cost). Without them (AVX2-only
// CPUs) it falls back to reference loops: measured on a Zen 3 (AVX2) machine,
// videopose3d_27f trained at 26 samples/s in bf16 against 1,034 in fp32.
bool cpu_has_fast_bf16();

// A one-line warning when `precision` is bf16 on a CPU `device` without fast bf16 kernels
// (say what to use instead), else "".
std::string bf16_warning(Precision precision, torch::Device device);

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
