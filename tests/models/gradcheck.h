// Finite-difference gradient check shared by every layer and model test: compares the
// autograd gradient of L = sum(f(inputs) * v), v a fixed random projection, with central
// differences of L, one input element at a time. Run it in double precision.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <sstream>
#include <vector>

namespace liftkit::testing {

struct GradcheckOptions {
  double eps = 1e-6;   // finite-difference step
  double atol = 1e-6;  // |analytic - numeric| <= atol + rtol * |numeric|
  double rtol = 1e-4;
  int64_t max_elements = 200;  // per input; elements are picked evenly across it
  uint64_t seed = 1234;        // for the projection v
};

using GradFn = std::function<torch::Tensor(const std::vector<torch::Tensor>&)>;

// inputs: double tensors; those with requires_grad() are checked. f must be
// deterministic (fix any dropout seed inside it).
inline ::testing::AssertionResult gradcheck(const GradFn& f, std::vector<torch::Tensor> inputs,
                                            const GradcheckOptions& opt = {}) {
  std::vector<torch::Tensor> checked;
  for (auto& x : inputs) {
    if (x.scalar_type() != torch::kDouble) {
      return ::testing::AssertionFailure() << "gradcheck: inputs must be double";
    }
    x = x.detach().clone().requires_grad_(x.requires_grad());
    if (x.requires_grad()) checked.push_back(x);
  }
  if (checked.empty()) return ::testing::AssertionFailure() << "gradcheck: nothing requires grad";

  const torch::Tensor y0 = f(inputs);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(opt.seed);
  const torch::Tensor v = at::randn(y0.sizes(), gen, torch::kDouble);
  auto loss = [&] { return (f(inputs) * v).sum(); };
  const auto analytic = torch::autograd::grad({(y0 * v).sum()}, checked);

  std::ostringstream failures;
  int64_t n_bad = 0;
  for (size_t k = 0; k < checked.size(); ++k) {
    torch::NoGradGuard no_grad;
    torch::Tensor flat = checked[k].view({-1});
    const torch::Tensor a = analytic[k].reshape({-1});
    const int64_t n = flat.numel();
    const int64_t step = std::max<int64_t>(1, n / opt.max_elements);
    for (int64_t i = 0; i < n; i += step) {
      const double orig = flat[i].item<double>();
      flat[i] = orig + opt.eps;
      const double lp = loss().item<double>();
      flat[i] = orig - opt.eps;
      const double lm = loss().item<double>();
      flat[i] = orig;
      const double numeric = (lp - lm) / (2 * opt.eps);
      const double got = a[i].item<double>();
      if (!(std::abs(got - numeric) <= opt.atol + opt.rtol * std::abs(numeric))) {
        if (n_bad++ < 5) {
          failures << "\n  input " << k << " element " << i << ": autograd " << got
                   << ", finite difference " << numeric;
        }
      }
    }
  }
  if (n_bad > 0) return ::testing::AssertionFailure() << n_bad << " mismatches" << failures.str();
  return ::testing::AssertionSuccess();
}

}  // namespace liftkit::testing
