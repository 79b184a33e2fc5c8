// The element loop of the fused Adam / AMSGrad step (adam_step.cpp), over one range of a
// contiguous float32 parameter and its state; plain C++, no LibTorch.
#pragma once

#include <cstdint>

namespace liftkit::train::detail {

// The step's constants, in float as the loop uses them.
struct AdamScalars {
  float b1, b2, one_b1, one_b2, step_size, inv_sqrt_bias2, eps, decay;
};

// Elements [begin, end): g = grad (+ decay * p), m = b1 m + (1 - b1) g,
// v = b2 v + (1 - b2) g^2, v = max(v_max, v) when v_max is not null (AMSGrad, stored back),
// p -= step_size m / (sqrt(v) inv_sqrt_bias2 + eps).
void adam_range(float* p, const float* grad, float* m, float* v, float* v_max, int64_t begin,
                int64_t end, const AdamScalars& k);

}  // namespace liftkit::train::detail
