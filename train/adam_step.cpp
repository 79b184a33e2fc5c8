// Fused Adam / AMSGrad (see adam_step.h): per element, one read of p, g, m, v (, v_max)
// and one write of each, split over threads with at::parallel_for; the loop is vectorised
// (adam_kernel.cpp).
#include "train/adam_step.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "train/adam_kernel.h"

namespace liftkit::train {
namespace {

bool fusable(const torch::Tensor& t) {
  return t.defined() && t.device().is_cpu() && t.scalar_type() == torch::kFloat32 && t.is_contiguous();
}

// The optimizer's state for `p`, created as Adam::step creates it (zeros, step 0).
torch::optim::AdamParamState& state_for(torch::optim::Adam& optimizer, const torch::Tensor& p, bool amsgrad) {
  auto& states = optimizer.state();
  const std::string key = c10::guts::to_string(p.unsafeGetTensorImpl());
  auto it = states.find(key);
  if (it == states.end()) {
    auto s = std::make_unique<torch::optim::AdamParamState>();
    s->step(0);
    s->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    s->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    if (amsgrad) s->max_exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
    it = states.emplace(key, std::move(s)).first;
  }
  return static_cast<torch::optim::AdamParamState&>(*it->second);
}

}  // namespace

void adam_step(torch::optim::Adam& optimizer) {
  for (auto& group : optimizer.param_groups()) {
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      if (!fusable(p) || !fusable(p.grad())) {
        optimizer.step();
        return;
      }
    }
  }
  torch::NoGradGuard no_grad;
  for (auto& group : optimizer.param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamOptions&>(group.options());
    const bool amsgrad = o.amsgrad();
    const double beta1 = std::get<0>(o.betas()), beta2 = std::get<1>(o.betas());
    for (auto& p : group.params()) {
      const torch::Tensor& grad = p.grad();
      if (!grad.defined()) continue;
      auto& s = state_for(optimizer, p, amsgrad);
      s.step(s.step() + 1);
      LIFTKIT_ASSERT(fusable(s.exp_avg()) && fusable(s.exp_avg_sq()) &&
                         (!amsgrad || fusable(s.max_exp_avg_sq())),
                     "Adam state must be contiguous float32 CPU like its parameter");
      const double bias1 = 1.0 - std::pow(beta1, static_cast<double>(s.step()));
      const double bias2 = 1.0 - std::pow(beta2, static_cast<double>(s.step()));
      detail::AdamScalars k;
      k.b1 = static_cast<float>(beta1);
      k.b2 = static_cast<float>(beta2);
      k.one_b1 = static_cast<float>(1.0 - beta1);
      k.one_b2 = static_cast<float>(1.0 - beta2);
      k.step_size = static_cast<float>(o.lr() / bias1);
      k.inv_sqrt_bias2 = static_cast<float>(1.0 / std::sqrt(bias2));
      k.eps = static_cast<float>(o.eps());
      k.decay = static_cast<float>(o.weight_decay());
      float* pp = p.data_ptr<float>();
      const float* gp = grad.data_ptr<float>();
      float* mp = s.exp_avg().data_ptr<float>();
      float* vp = s.exp_avg_sq().data_ptr<float>();
      float* vmax = amsgrad ? s.max_exp_avg_sq().data_ptr<float>() : nullptr;
      at::parallel_for(0, p.numel(), /*grain_size=*/32768, [&](int64_t begin, int64_t end) {
        detail::adam_range(pp, gp, mp, vp, vmax, begin, end, k);
      });
    }
  }
}

}  // namespace liftkit::train
