// Data-parallel step context (see data_parallel.h).
#include "train/data_parallel.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "core/error.h"
#include "train/stop_signals.h"

namespace liftkit::train {

RankFault RankFault::from_environment() {
  RankFault f;
  const char* text = std::getenv("LIFTKIT_TEST_RANK_FAULT");
  if (text == nullptr) return f;
  char kind[8] = {};
  long long step = 0;
  if (std::sscanf(text, "%d:%7[a-z]:%lld", &f.rank, kind, &step) != 3)
    throw UsageError(std::string("LIFTKIT_TEST_RANK_FAULT=") + text + ": expected RANK:kill|hang|wait:STEP");
  const std::string k = kind;
  if (k == "kill") f.kind = Kind::kKill;
  else if (k == "hang") f.kind = Kind::kHang;
  else if (k == "wait") f.kind = Kind::kWait;
  else throw UsageError(std::string("LIFTKIT_TEST_RANK_FAULT=") + text + ": expected RANK:kill|hang|wait:STEP");
  f.step = step;
  return f;
}

void RankFault::at_step(int rank_now, int64_t step_now) const {
  if (rank_now != rank || step_now != step) return;
  if (kind == Kind::kKill) ::_exit(137);
  if (kind == Kind::kHang)
    while (true) ::pause();
  if (const char* mark = std::getenv("LIFTKIT_TEST_FAULT_MARK")) std::ofstream(mark) << step_now << "\n";
  for (int i = 0; i < 12000 && pending_stop_signal() == 0; ++i) ::usleep(10000);
}

void StepContext::broadcast_buffers() {
  if (float_buffers.empty()) return;
  torch::NoGradGuard no_grad;
  // Rank 0 packs its buffers; the broadcast overwrites the others' flat copy, which they
  // unpack.
  const bool root = rank() == 0;
  int64_t at = 0;
  if (root)
    for (const auto& b : float_buffers) {
      flat_buffers.narrow(0, at, b.numel()).copy_(b.reshape({-1}));
      at += b.numel();
    }
  group->broadcast_from_rank0(flat_buffers);
  if (root) return;
  at = 0;
  for (auto& b : float_buffers) {
    b.copy_(flat_buffers.narrow(0, at, b.numel()).view_as(b));
    at += b.numel();
  }
}

DataParallel::DataParallel(ProcessGroup* group, torch::nn::Module& model, bool sync_bn,
                           models::Precision precision) {
  context_.precision = precision;
  if (group == nullptr) return;
  torch::NoGradGuard no_grad;
  for (auto& p : model.parameters()) group->broadcast_from_rank0(p);
  for (auto& b : model.buffers()) group->broadcast_from_rank0(b);
  gradients_ = std::make_unique<GradientAllReduce>(model.parameters(), *group);
  if (sync_bn)
    bn_sync_ = std::make_unique<models::ScopedBatchNormSync>([group](torch::Tensor& t) { group->all_reduce_sum(t); });
  context_.group = group;
  context_.gradients = gradients_.get();
  if (!sync_bn) {
    int64_t numel = 0;
    for (auto& b : model.buffers())
      if (b.is_floating_point()) {
        context_.float_buffers.push_back(b);
        numel += b.numel();
      }
    // Buffers of one dtype (the model's); num_batches_tracked counts alike on every rank.
    if (numel > 0) context_.flat_buffers = torch::empty({numel}, context_.float_buffers[0].options());
  }
  context_.fault = RankFault::from_environment();
}

void reduce_step(StepContext& parallel, double& loss_sum_m, int64_t& samples, int& signal,
                 std::vector<double>* extra) {
  if (parallel.group == nullptr) return;
  std::vector<double> values{loss_sum_m, static_cast<double>(samples), signal == SIGINT ? 1.0 : 0.0,
                             signal != 0 && signal != SIGINT ? 1.0 : 0.0};
  if (extra != nullptr) values.insert(values.end(), extra->begin(), extra->end());
  torch::Tensor t = torch::tensor(values, torch::kDouble);
  parallel.group->all_reduce_sum(t);
  const double* v = t.data_ptr<double>();
  loss_sum_m = v[0];
  samples = static_cast<int64_t>(std::llround(v[1]));
  signal = v[2] > 0.0 ? SIGINT : v[3] > 0.0 ? SIGTERM : 0;
  if (extra != nullptr) std::copy(v + 4, v + 4 + extra->size(), extra->begin());
}

}  // namespace liftkit::train
