// Data-parallel training on PyTorch's own engine, c10d: where this process stands in a job
// (the torchrun environment), the process group (Gloo on CPU, NCCL on CUDA, over a
// TCPStore that rank 0 hosts), and the bucketed gradient all-reduce that overlaps backward.
// docs/scaling.md shows launches with --nproc, torchrun and Slurm.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace liftkit::train {

// This process's place in a job, from the environment torchrun sets (and a Slurm script
// exports): WORLD_SIZE, RANK, LOCAL_RANK, MASTER_ADDR, MASTER_PORT.
struct DistributedEnv {
  int world_size = 1;        // 1: not a data-parallel job
  int rank = 0;              // 0 .. world_size - 1; rank 0 writes the run's files
  int local_rank = 0;        // rank on this machine (picks cuda:<local_rank> for --device cuda)
  std::string master_addr;   // where rank 0 hosts the TCPStore
  int master_port = 0;
};

// WORLD_SIZE unset (or 1): a single process. Otherwise RANK, MASTER_ADDR and MASTER_PORT
// must be set and valid (LOCAL_RANK defaults to RANK); throws liftkit::UsageError naming
// the variable and what was expected.
DistributedEnv distributed_env_from_environment();

// "gloo" or "nccl"; "" picks from the device (NCCL on CUDA, Gloo on the CPU).
std::string resolve_backend(const std::string& requested, const torch::Device& device);

// One process group for the job. Every collective fails after `timeout` (a rank that died
// fails its peers at once through the closed connection; one that hangs, after the
// timeout); the error then names the ranks that stopped answering (a roll call over the
// store) and rank 0's address when the store itself is gone.
class ProcessGroup {
 public:
  // `device`: where NCCL's collectives run (CPU tensors given to an NCCL group are staged
  // through it); Gloo works on CPU tensors.
  ProcessGroup(const DistributedEnv& env, const std::string& backend, std::chrono::seconds timeout,
               torch::Device device = torch::kCPU);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  int rank() const { return env_.rank; }
  int size() const { return env_.world_size; }
  const std::string& backend() const { return backend_; }

  // Sums `t` over every rank, in place (blocking).
  void all_reduce_sum(torch::Tensor& t);
  // Starts summing `t` in place; wait() on the result before reading it.
  class Pending;
  std::unique_ptr<Pending> all_reduce_sum_async(torch::Tensor& t);
  // Rank 0's `t` copied into every rank's `t`.
  void broadcast_from_rank0(torch::Tensor& t);
  // Rank 0's text on every rank.
  std::string broadcast_text_from_rank0(const std::string& text);
  void barrier();

  // Before a rank exits with an error: records `message` in the store, so that the ranks
  // waiting for it report it instead of a connection error.
  void report_failure(const std::string& message) noexcept;

  // Rethrows a collective's failure as liftkit::Error naming the ranks that did not answer
  // (what `what` was doing is part of the message).
  [[noreturn]] void fail(const std::string& what, const std::exception& error);

  struct Impl;

 private:
  DistributedEnv env_;
  std::string backend_;
  std::chrono::seconds timeout_;
  torch::Device device_;
  bool failed_ = false;  // a collective failed (fail() was called)
  std::unique_ptr<Impl> impl_;
};

class ProcessGroup::Pending {
 public:
  virtual ~Pending() = default;
  virtual void wait() = 0;
};

// The data-parallel gradient average: hooks on every parameter copy each gradient into a
// flat bucket as backward produces it, and a bucket's all-reduce starts as soon as its last
// gradient is in (buckets in reverse parameter order, the order backward produces them,
// launched strictly in order so every rank issues the same sequence), overlapping the rest
// of backward. finish() waits and writes sum over ranks of weight_r * grad_r back into
// p.grad(); with weight_r = this rank's share of the global batch, that is the gradient of
// the global batch's mean loss.
class GradientAllReduce {
 public:
  GradientAllReduce(const std::vector<torch::Tensor>& parameters, ProcessGroup& group,
                    int64_t bucket_bytes = int64_t{25} << 20);
  ~GradientAllReduce();
  GradientAllReduce(const GradientAllReduce&) = delete;
  GradientAllReduce& operator=(const GradientAllReduce&) = delete;

  void begin(double weight);  // before backward
  void finish();              // after backward, before the optimizer step

  int64_t buckets() const { return static_cast<int64_t>(buckets_.size()); }
  int64_t bytes_per_step() const;  // bytes all-reduced per step (every bucket once)

 private:
  struct Bucket {
    torch::Tensor flat;             // [sum numel], the parameters' dtype and device
    std::vector<size_t> params;     // indices into params_
    std::vector<int64_t> offsets;   // element offset of each in flat
    int64_t ready = 0;              // gradients copied in this step
    std::unique_ptr<ProcessGroup::Pending> pending;
  };
  void on_gradient(size_t param, const torch::Tensor& grad);
  void launch_ready();

  std::vector<torch::Tensor> params_;
  ProcessGroup& group_;
  std::vector<Bucket> buckets_;
  std::vector<size_t> bucket_of_, slot_of_;
  std::vector<int64_t> hooks_;  // register_hook handles, removed by the destructor
  std::vector<bool> seen_;
  size_t next_launch_ = 0;
  double weight_ = 1.0;
  bool active_ = false;
};

}  // namespace liftkit::train
