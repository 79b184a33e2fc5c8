// BatchNorm statistics across data-parallel ranks (see layers.h): the installed all-reduce,
// and the LibTorch-ops path that any device and dtype can take. The fused CPU kernel
// (fused_bn.cpp) calls the same all-reduce on its double sums.
#include "models/layers.h"

#include <cmath>

namespace liftkit::models {
namespace {

// Process-wide, not per thread: CUDA runs backward on the autograd engine's device threads.
const AllReduceSum* t_sync = nullptr;

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// y = sum over ranks of t; the gradient of a sum over ranks is the sum over ranks of the
// gradients (each rank's backward receives what every rank's loss says about y).
struct AllReduceSumFn : public torch::autograd::Function<AllReduceSumFn> {
  static torch::Tensor forward(AutogradContext*, const torch::Tensor& t) {
    torch::Tensor out = t.detach().clone();
    (*t_sync)(out);
    return out;
  }
  static variable_list backward(AutogradContext*, variable_list grads) {
    TORCH_CHECK(t_sync != nullptr, "sync_bn backward outside the data-parallel step that ran forward");
    torch::Tensor g = grads[0].contiguous().clone();
    (*t_sync)(g);
    return {g};
  }
};

}  // namespace

const AllReduceSum* batch_norm_sync() { return t_sync; }

ScopedBatchNormSync::ScopedBatchNormSync(AllReduceSum sync) : sync_(std::move(sync)), previous_(t_sync) {
  t_sync = &sync_;
}
ScopedBatchNormSync::~ScopedBatchNormSync() { t_sync = previous_; }

double count_batch_norm_batch(torch::nn::BatchNorm1d& bn) {
  torch::NoGradGuard no_grad;
  bn->num_batches_tracked += 1;
  return bn->options.momentum().has_value() ? *bn->options.momentum()
                                            : 1.0 / bn->num_batches_tracked.item<double>();
}

torch::Tensor batch_norm_rows(const torch::Tensor& x, torch::nn::BatchNorm1d& bn) {
  if (t_sync == nullptr || !bn->is_training() || !bn->options.track_running_stats()) return bn(x);
  TORCH_CHECK(x.dim() == 2 && x.size(1) == bn->options.num_features(), "batch_norm_rows: x must be [N, ",
              bn->options.num_features(), "], got ", x.sizes());
  // Sums in double (a float sum of ~10^4 rows loses digits the variance needs), on x's device.
  const torch::Tensor xd = x.to(torch::kDouble);
  const int64_t c = x.size(1);
  torch::Tensor count = torch::full({1}, static_cast<double>(x.size(0)), xd.options());
  (*t_sync)(count);
  const double rows = count.item<double>();
  TORCH_CHECK(rows > 1, "batch_norm_rows: training-mode batch norm needs more than one row over all ranks");
  const torch::Tensor sums = AllReduceSumFn::apply(torch::cat({xd.sum(0), (xd * xd).sum(0)}));
  const torch::Tensor mean = sums.slice(0, 0, c) / rows;                    // [C]
  const torch::Tensor var = (sums.slice(0, c, 2 * c) / rows - mean * mean).clamp_min(0.0);  // biased
  const torch::Tensor invstd = torch::rsqrt(var + bn->options.eps());
  torch::Tensor y = ((xd - mean) * invstd).to(x.scalar_type());
  if (bn->options.affine()) y = y * bn->weight + bn->bias;
  {
    // BatchNorm1d::forward's bookkeeping, with the statistics of all ranks.
    torch::NoGradGuard no_grad;
    const double factor = count_batch_norm_batch(bn);
    auto& rm = bn->running_mean;
    auto& rv = bn->running_var;
    rm.mul_(1.0 - factor).add_(mean.detach().to(rm.scalar_type()), factor);
    rv.mul_(1.0 - factor).add_(var.detach().to(rv.scalar_type()), factor * rows / (rows - 1.0));
  }
  return y;
}

}  // namespace liftkit::models
