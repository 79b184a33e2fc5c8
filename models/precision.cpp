// ScopedPrecision: LibTorch autocast in bfloat16 for one forward pass (see precision.h).
#include "models/precision.h"

#include <ATen/autocast_mode.h>

#include "core/error.h"

namespace liftkit::models {

Precision parse_precision(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  throw UsageError("precision '" + name + "': expected fp32 or bf16");
}

const char* precision_name(Precision precision) { return precision == Precision::kBf16 ? "bf16" : "fp32"; }

bool cpu_has_fast_bf16() {
#if defined(__x86_64__) && defined(__GNUC__)
  return __builtin_cpu_supports("avx512bf16") ||
         (__builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
          __builtin_cpu_supports("avx512dq"));
#else
  return true;  // other architectures: nothing known to warn about
#endif
}

std::string bf16_warning(Precision precision, torch::Device device) {
  if (precision != Precision::kBf16 || !device.is_cpu() || cpu_has_fast_bf16()) return "";
  return "warning: bf16 on this CPU runs oneDNN's reference kernels (no AVX-512 BF16 or AVX-512 BW/VL/DQ): "
         "tens of times slower than fp32 (use train.precision = fp32 / --precision fp32 here)";
}

ScopedPrecision::ScopedPrecision(Precision precision, torch::Device device)
    : active_(precision == Precision::kBf16), cuda_(!device.is_cpu()) {
  if (!active_) return;
  if (cuda_) {
    previous_enabled_ = at::autocast::is_enabled();
    previous_dtype_ = at::autocast::get_autocast_gpu_dtype();
    at::autocast::set_enabled(true);
    at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
  } else {
    previous_enabled_ = at::autocast::is_cpu_enabled();
    previous_dtype_ = at::autocast::get_autocast_cpu_dtype();
    at::autocast::set_cpu_enabled(true);
    at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
  }
  at::autocast::increment_nesting();
}

ScopedPrecision::~ScopedPrecision() {
  if (!active_) return;
  // As torch.autocast's exit: the outermost guard drops the cached bf16 weight copies.
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  if (cuda_) {
    at::autocast::set_enabled(previous_enabled_);
    at::autocast::set_autocast_gpu_dtype(previous_dtype_);
  } else {
    at::autocast::set_cpu_enabled(previous_enabled_);
    at::autocast::set_autocast_cpu_dtype(previous_dtype_);
  }
}

ScopedFullPrecision::ScopedFullPrecision()
    : cpu_(at::autocast::is_cpu_enabled()), cuda_(at::autocast::is_enabled()) {
  if (cpu_) at::autocast::set_cpu_enabled(false);
  if (cuda_) at::autocast::set_enabled(false);
}

ScopedFullPrecision::~ScopedFullPrecision() {
  if (cpu_) at::autocast::set_cpu_enabled(true);
  if (cuda_) at::autocast::set_enabled(true);
}

torch::Tensor full_precision(const torch::Tensor& t) {
  return t.scalar_type() == torch::kBFloat16 ? t.to(torch::kFloat) : t;
}

}  // namespace liftkit::models
