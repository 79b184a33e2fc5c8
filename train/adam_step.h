// One Adam / AMSGrad update fused into a single pass per parameter. LibTorch's Adam::step
// makes about ten passes over every parameter (and allocates two temporaries); on the
// 8.6M-parameter 27-frame model that was ~170 ms a step on 2 cores, more than the
// elementwise work needs. The state lives in the torch::optim::Adam object itself, so its
// save()/load() (checkpoints) work unchanged.
#pragma once

#include <torch/torch.h>

namespace liftkit::train {

// Same update as optimizer.step() (PyTorch's Adam, with weight decay and AMSGrad from the
// optimizer's options), up to float rounding. Parameters without a gradient are skipped.
// Falls back to optimizer.step() unless every parameter is a contiguous float32 CPU tensor.
void adam_step(torch::optim::Adam& optimizer);

}  // namespace liftkit::train
