// What one training step needs in a data-parallel run beyond the model (train/distributed.h
// holds the process group and the gradient all-reduce): replicas that start equal, rank 0's
// BatchNorm statistics copied to every rank after each step (or synchronised BN), per-rank
// dropout seeds, the per-step reduction of loss and stop signals, and the test faults.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <torch/torch.h>

#include "models/layers.h"
#include "models/model.h"
#include "models/precision.h"
#include "train/distributed.h"

namespace liftkit::train {

// LIFTKIT_TEST_RANK_FAULT=R:kill:S, R:hang:S or R:wait:S (tests/cli/test_distributed.py):
// at the start of its S-th step in this process, rank R ends with _exit(137), stops
// answering, or waits until it receives a stop signal (at most 120 s). Before `wait` waits it
// creates the file named by LIFTKIT_TEST_FAULT_MARK (when set), so a test knows the job is
// inside that step before it sends the signal.
struct RankFault {
  enum class Kind { kKill, kHang, kWait };
  int rank = -1;
  Kind kind = Kind::kKill;
  int64_t step = 0;
  // Throws liftkit::UsageError for a malformed variable.
  static RankFault from_environment();
  void at_step(int rank_now, int64_t step_now) const;
};

// The step context of one process: its precision and, in a data-parallel run, the group,
// the gradient all-reduce and the buffer broadcast (null group: a single process).
struct StepContext {
  ProcessGroup* group = nullptr;
  GradientAllReduce* gradients = nullptr;
  RankFault fault;
  int64_t steps_run = 0;  // steps this process has started (for the fault)
  // Ranks > 0 reseed torch's generator (their dropout masks) before every step from this
  // epoch seed and the step number, so that a mid-epoch resume (which restores rank 0's
  // generator only) reproduces their masks too.
  uint64_t dropout_seed = 0;
  // Per-rank BatchNorm (no sync_bn): rank 0's running statistics are copied to every rank
  // after each step (as DDP's broadcast_buffers), so that validation, the saved model and a
  // resume see one set of statistics. Empty otherwise.
  torch::Tensor flat_buffers;                // [sum numel] of the float buffers
  std::vector<torch::Tensor> float_buffers;  // views into the model
  models::Precision precision = models::Precision::kFp32;  // of the training step (validation stays fp32)

  int rank() const { return group ? group->rank() : 0; }
  int world() const { return group ? group->size() : 1; }
  void broadcast_buffers();
};

// A data-parallel run's shared state for the lifetime of the training call: rank 0's
// weights and buffers broadcast to every rank, the gradient all-reduce over `model`'s
// parameters (the pose model, or a module holding it and the trajectory model), synchronised BatchNorm with `sync_bn` (else the buffer broadcast of
// StepContext), the rank fault from the environment. A single process (null group) gets
// a context with only its precision.
class DataParallel {
 public:
  DataParallel(ProcessGroup* group, torch::nn::Module& model, bool sync_bn, models::Precision precision);
  DataParallel(const DataParallel&) = delete;
  DataParallel& operator=(const DataParallel&) = delete;
  StepContext& context() { return context_; }
  const GradientAllReduce* gradients() const { return gradients_.get(); }

 private:
  std::unique_ptr<GradientAllReduce> gradients_;
  std::unique_ptr<models::ScopedBatchNormSync> bn_sync_;
  StepContext context_;
};

// Sums (loss x samples, samples, SIGINTs, SIGTERMs) over the ranks of one step, so that
// every rank logs the same loss and all stop after the same step, for the same reason
// (SIGINT wins). `signal`: this rank's stop signal or 0, then the job's. `extra` (the
// trajectory and semi-supervised terms' sums) is summed too. No-op alone.
void reduce_step(StepContext& parallel, double& loss_sum_m, int64_t& samples, int& signal,
                 std::vector<double>* extra = nullptr);

}  // namespace liftkit::train
