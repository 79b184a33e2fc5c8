// The fused Adam step against LibTorch's Adam: same trajectory over several steps (AMSGrad
// on and off, with weight decay), and its state serialises through Adam::save/load; the
// vectorised element loop rounds exactly as the same formula in scalar float does.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "train/adam_kernel.h"
#include "train/adam_step.h"

namespace liftkit::train {
namespace {

void compare_trajectories(bool amsgrad, double weight_decay) {
  torch::manual_seed(3);
  auto a = torch::randn({1000, 7}).requires_grad_();
  auto b = torch::randn({300}).requires_grad_();
  const auto a_initial = a.detach().clone();
  auto a2 = a.detach().clone().requires_grad_();
  auto b2 = b.detach().clone().requires_grad_();
  auto options = torch::optim::AdamOptions(1e-2).amsgrad(amsgrad).weight_decay(weight_decay);
  torch::optim::Adam reference({a, b}, options);
  torch::optim::Adam fused({a2, b2}, options);
  for (int step = 0; step < 6; ++step) {
    // Gradients that change sign and scale, so v_max matters for AMSGrad.
    const double scale = step % 2 ? 0.1 : 3.0;
    auto g_a = torch::randn({1000, 7}) * scale, g_b = torch::randn({300}) * scale;
    a.mutable_grad() = g_a.clone();
    b.mutable_grad() = g_b.clone();
    a2.mutable_grad() = g_a.clone();
    b2.mutable_grad() = g_b.clone();
    reference.step();
    adam_step(fused);
  }
  EXPECT_TRUE(torch::allclose(a, a2, 1e-5, 1e-6)) << (a - a2).abs().max().item<double>();
  EXPECT_TRUE(torch::allclose(b, b2, 1e-5, 1e-6)) << (b - b2).abs().max().item<double>();
  // The parameters moved (the comparison is not trivially true).
  EXPECT_GT((a - a_initial).abs().mean().item<double>(), 1e-3);

  // Fused state saved and loaded into a LibTorch Adam continues the same trajectory.
  torch::serialize::OutputArchive out;
  fused.save(out);
  std::ostringstream bytes;
  out.save_to(bytes);
  auto a3 = a2.detach().clone().requires_grad_();
  auto b3 = b2.detach().clone().requires_grad_();
  torch::optim::Adam restored({a3, b3}, options);
  torch::serialize::InputArchive in;
  std::istringstream stream(bytes.str());
  in.load_from(stream);
  restored.load(in);
  auto g_a = torch::randn({1000, 7}), g_b = torch::randn({300});
  a2.mutable_grad() = g_a.clone();
  b2.mutable_grad() = g_b.clone();
  a3.mutable_grad() = g_a.clone();
  b3.mutable_grad() = g_b.clone();
  adam_step(fused);
  restored.step();
  EXPECT_TRUE(torch::allclose(a2, a3, 1e-5, 1e-6));
}

TEST(AdamStep, MatchesLibTorchAmsgrad) { compare_trajectories(true, 0.0); }
TEST(AdamStep, MatchesLibTorchPlainAdam) { compare_trajectories(false, 0.0); }
TEST(AdamStep, MatchesLibTorchWithWeightDecay) { compare_trajectories(true, 0.01); }

TEST(AdamStep, SkipsParametersWithoutGradients) {
  auto a = torch::ones({10}).requires_grad_();
  auto b = torch::ones({10}).requires_grad_();
  torch::optim::Adam opt({a, b}, torch::optim::AdamOptions(0.1));
  a.mutable_grad() = torch::ones({10});
  adam_step(opt);
  EXPECT_TRUE(torch::allclose(a, torch::full({10}, 0.9f)));  // first step moves by lr
  EXPECT_TRUE(torch::equal(b, torch::ones({10})));
}

// The clone this CPU runs (AVX-512 here) against a plain scalar loop, bit for bit, at a
// length with a vector tail and a begin that is not vector-aligned; every variant.
TEST(AdamStep, VectorLoopRoundsAsTheScalarFormula) {
  const int64_t n = 1003, begin = 5;
  torch::manual_seed(11);
  auto rand = [&](double scale, bool positive) {
    torch::Tensor t = torch::randn({n}) * scale;
    if (positive) t = t.abs();
    return std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + n);
  };
  for (const bool amsgrad : {false, true}) {
    for (const float decay : {0.0f, 0.01f}) {
      const detail::AdamScalars k{0.9f, 0.999f, 0.1f, 0.001f, 3e-3f, 1.7f, 1e-8f, decay};
      std::vector<float> p = rand(1, false), g = rand(1e-2, false), m = rand(1e-3, false),
                         v = rand(1e-5, true), vmax = rand(2e-5, true);
      std::vector<float> p2 = p, m2 = m, v2 = v, vmax2 = vmax;
      detail::adam_range(p.data(), g.data(), m.data(), v.data(), amsgrad ? vmax.data() : nullptr, begin, n, k);
      for (int64_t i = begin; i < n; ++i) {
        volatile float gi = decay != 0.0f ? g[i] + k.decay * p2[i] : g[i];  // volatile: stays scalar
        const float mi = k.b1 * m2[i] + k.one_b1 * gi;
        float vi = k.b2 * v2[i] + k.one_b2 * gi * gi;
        m2[i] = mi;
        v2[i] = vi;
        if (amsgrad) vi = vmax2[i] = std::max(vmax2[i], vi);
        p2[i] -= k.step_size * mi / (std::sqrt(vi) * k.inv_sqrt_bias2 + k.eps);
      }
      EXPECT_EQ(p, p2) << "amsgrad " << amsgrad << " decay " << decay;
      EXPECT_EQ(m, m2);
      EXPECT_EQ(v, v2);
      EXPECT_EQ(vmax, vmax2);
    }
  }
}

}  // namespace
}  // namespace liftkit::train
