// The --device option shared by every command that runs a model.
#include "core/error.h"
#include "models/model.h"

namespace liftkit::models {

torch::Device parse_device(const std::string& name) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda" || name.rfind("cuda:", 0) == 0) {
    if (!torch::cuda::is_available())
      throw UsageError("--device " + name + ": no CUDA device is available to this LibTorch build");
    try {
      return torch::Device(name);
    } catch (const c10::Error&) {
      throw UsageError("--device " + name + ": expected cuda or cuda:N");
    }
  }
  throw UsageError("--device " + name + ": expected cpu, cuda or cuda:N");
}

}  // namespace liftkit::models
