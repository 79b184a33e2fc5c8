// Data-parallel building blocks, two ranks in one process (a thread each, Gloo over
// loopback): the bucketed gradient all-reduce gives the gradient of the global batch's
// mean loss, whatever the bucket size; a rank that stops answering fails its peer within
// the timeout with an error naming it; the torchrun environment is parsed strictly.
#include <gtest/gtest.h>

#include <cstdlib>
#include <future>
#include <mutex>
#include <optional>
#include <thread>

#include "core/error.h"
#include "tests/common/test_support.h"
#include "train/distributed.h"
#include "train/launcher.h"

namespace liftkit::train {
namespace {

DistributedEnv env_of(int rank, int port) {
  DistributedEnv e;
  e.world_size = 2;
  e.rank = rank;
  e.local_rank = rank;
  e.master_addr = "127.0.0.1";
  e.master_port = port;
  return e;
}

// A small two-layer net, identical on every rank (same seed). The ranks of a test are
// threads of one process sharing torch's default generator: construction holds a lock, or
// two ranks' draws interleave and their nets differ.
struct Net {
  torch::nn::Linear a{nullptr}, b{nullptr};
  Net() {
    static std::mutex seeding;
    std::lock_guard<std::mutex> lock(seeding);
    torch::manual_seed(7);
    a = torch::nn::Linear(5, 8);
    b = torch::nn::Linear(8, 3);
  }
  std::vector<torch::Tensor> parameters() const {
    auto p = a->parameters();
    for (auto& q : b->parameters()) p.push_back(q);
    return p;
  }
  torch::Tensor loss(const torch::Tensor& x, const torch::Tensor& y) {
    return (b->forward(torch::tanh(a->forward(x))) - y).pow(2).mean();
  }
};

std::vector<torch::Tensor> grads_of(const Net& net) {
  std::vector<torch::Tensor> g;
  for (const auto& p : net.parameters()) g.push_back(p.grad().clone());
  return g;
}

TEST(GradientAllReduce, AveragesToTheGlobalBatchGradientForAnyBucketSize) {
  torch::manual_seed(1);
  const torch::Tensor x = torch::randn({10, 5}), y = torch::randn({10, 3});
  // The reference: one process, the whole batch.
  Net whole;
  whole.loss(x, y).backward();
  const std::vector<torch::Tensor> expected = grads_of(whole);
  // Ranks take 4 and 6 rows: their losses are weighted by 4/10 and 6/10.
  const int64_t split = 4;
  for (const int64_t bucket_bytes : {int64_t{1}, int64_t{100}, int64_t{25} << 20}) {
    const int port = free_loopback_port();
    auto run_rank = [&](int rank) {
      ProcessGroup group(env_of(rank, port), "gloo", std::chrono::seconds(20));
      Net net;
      GradientAllReduce gradients(net.parameters(), group, bucket_bytes);
      const auto rows = rank == 0 ? torch::indexing::Slice(0, split) : torch::indexing::Slice(split, 10);
      const torch::Tensor xr = x.index({rows}), yr = y.index({rows});
      gradients.begin(static_cast<double>(xr.size(0)) / 10.0);
      net.loss(xr, yr).backward();
      gradients.finish();
      return std::make_pair(grads_of(net), gradients.buckets());
    };
    auto other = std::async(std::launch::async, run_rank, 1);
    const auto [mine, buckets] = run_rank(0);
    const auto theirs = other.get().first;
    // Reverse order: [b.bias 12 B, b.weight 96 B] reach 100 B, then [a.bias, a.weight].
    EXPECT_EQ(buckets, bucket_bytes == 1 ? 4 : bucket_bytes == 100 ? 2 : 1) << bucket_bytes;
    for (size_t i = 0; i < expected.size(); ++i) {
      EXPECT_TRUE(torch::allclose(mine[i], expected[i], 1e-5, 1e-6)) << "parameter " << i << " bucket " << bucket_bytes;
      EXPECT_TRUE(torch::equal(mine[i], theirs[i])) << "ranks disagree on parameter " << i;
    }
  }
}

TEST(GradientAllReduce, WithoutItEachRankKeepsItsOwnGradient) {
  // The negative control: the same two halves without the all-reduce differ from the whole.
  torch::manual_seed(1);
  const torch::Tensor x = torch::randn({10, 5}), y = torch::randn({10, 3});
  Net whole, half;
  whole.loss(x, y).backward();
  half.loss(x.slice(0, 0, 4), y.slice(0, 0, 4)).backward();
  EXPECT_FALSE(torch::allclose(grads_of(half)[0], grads_of(whole)[0], 1e-3, 1e-4));
}

TEST(ProcessGroup, ARankThatStopsAnsweringFailsItsPeerNamingIt) {
  const int port = free_loopback_port();
  std::promise<void> done;
  // Rank 1 joins, then never takes part in the all-reduce (as a hung rank).
  std::thread silent([&] {
    ProcessGroup group(env_of(1, port), "gloo", std::chrono::seconds(2));
    done.get_future().wait();
  });
  std::string message;
  {
    ProcessGroup group(env_of(0, port), "gloo", std::chrono::seconds(2));
    torch::Tensor t = torch::ones({4});
    const auto start = std::chrono::steady_clock::now();
    message = testing::message_of<Error>([&] { group.all_reduce_sum(t); });
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_LT(seconds, 15.0) << "the timeout (2 s) and the roll call (2 s) bound the wait";
    done.set_value();
  }
  silent.join();
  EXPECT_NE(message.find("rank 0 of 2"), std::string::npos) << message;
  EXPECT_NE(message.find("rank 1 stopped answering"), std::string::npos) << message;
  EXPECT_NE(message.find("--dist-timeout 2 s"), std::string::npos) << message;
}

TEST(ProcessGroup, ARankThatReportsItsFailureIsQuoted) {
  const int port = free_loopback_port();
  std::promise<void> reported;
  std::thread failing([&] {
    ProcessGroup group(env_of(1, port), "gloo", std::chrono::seconds(3));
    group.report_failure("data.h5: /S1/Walk/positions_2d: expected [T, 17, 2]");
    reported.set_value();
    std::this_thread::sleep_for(std::chrono::seconds(4));
  });
  std::string message;
  {
    ProcessGroup group(env_of(0, port), "gloo", std::chrono::seconds(3));
    reported.get_future().wait();
    torch::Tensor t = torch::ones({4});
    message = testing::message_of<Error>([&] { group.all_reduce_sum(t); });
  }
  failing.join();
  EXPECT_NE(message.find("rank 1 failed: data.h5: /S1/Walk/positions_2d: expected [T, 17, 2]"), std::string::npos)
      << message;
}

class ScopedEnv {
 public:
  ScopedEnv(std::initializer_list<std::pair<const char*, const char*>> vars) {
    for (const char* name : {"WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) {
      const char* old = std::getenv(name);
      saved_.emplace_back(name, old ? std::optional<std::string>(old) : std::nullopt);
      ::unsetenv(name);
    }
    for (const auto& [name, value] : vars) ::setenv(name, value, 1);
  }
  ~ScopedEnv() {
    for (const auto& [name, value] : saved_) {
      if (value) ::setenv(name.c_str(), value->c_str(), 1);
      else ::unsetenv(name.c_str());
    }
  }

 private:
  std::vector<std::pair<std::string, std::optional<std::string>>> saved_;
};

TEST(DistributedEnv, ReadsTheTorchrunVariables) {
  {
    const ScopedEnv env({});
    EXPECT_EQ(distributed_env_from_environment().world_size, 1);
  }
  {
    const ScopedEnv env({{"WORLD_SIZE", "4"}, {"RANK", "3"}, {"LOCAL_RANK", "1"}, {"MASTER_ADDR", "node7"},
                         {"MASTER_PORT", "29500"}});
    const DistributedEnv e = distributed_env_from_environment();
    EXPECT_EQ(e.world_size, 4);
    EXPECT_EQ(e.rank, 3);
    EXPECT_EQ(e.local_rank, 1);
    EXPECT_EQ(e.master_addr, "node7");
    EXPECT_EQ(e.master_port, 29500);
  }
}

TEST(DistributedEnv, RefusesMissingOrBadValuesNamingTheVariable) {
  const std::vector<std::pair<std::vector<std::pair<const char*, const char*>>, std::string>> cases = {
      {{{"WORLD_SIZE", "2"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "1"}}, "RANK is not set"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "2"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "1"}}, "RANK=2: expected an integer in [0, 1]"},
      {{{"WORLD_SIZE", "two"}}, "WORLD_SIZE=two"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_PORT", "1"}}, "MASTER_ADDR is not set"},
      {{{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_ADDR", "h"}, {"MASTER_PORT", "70000"}}, "MASTER_PORT=70000"},
  };
  for (const auto& [vars, expected] : cases) {
    const ScopedEnv env({});
    for (const auto& [name, value] : vars) ::setenv(name, value, 1);
    const std::string message = testing::message_of<UsageError>([] { distributed_env_from_environment(); });
    EXPECT_NE(message.find(expected), std::string::npos) << message;
  }
}

}  // namespace
}  // namespace liftkit::train
