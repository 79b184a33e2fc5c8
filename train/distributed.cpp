// c10d process groups and the bucketed gradient all-reduce (see distributed.h).
#include "train/distributed.h"

#include <fmt/format.h>

// USE_C10D_GLOO / USE_C10D_NCCL come with LibTorch's own CMake target, as its build had them.
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <thread>

#include "core/error.h"

namespace liftkit::train {
namespace {

// An environment variable as an integer in [lo, hi], or `fallback` when unset.
int env_int(const char* name, int lo, int hi, int fallback, bool required) {
  const char* text = std::getenv(name);
  if (text == nullptr || *text == '\0') {
    if (required)
      throw UsageError(fmt::format("{} is not set: a data-parallel process (WORLD_SIZE > 1) needs WORLD_SIZE, "
                                   "RANK, MASTER_ADDR and MASTER_PORT, as torchrun sets them",
                                   name));
    return fallback;
  }
  char* end = nullptr;
  errno = 0;
  const long value = std::strtol(text, &end, 10);
  if (errno != 0 || end == text || *end != '\0' || value < lo || value > hi)
    throw UsageError(fmt::format("{}={}: expected an integer in [{}, {}]", name, text, lo, hi));
  return static_cast<int>(value);
}

std::string first_line(const std::string& text) {
  const size_t end = text.find('\n');
  return end == std::string::npos ? text : text.substr(0, end);
}

bool is_loopback(const std::string& addr) {
  return addr == "localhost" || addr.rfind("127.", 0) == 0 || addr == "::1";
}

constexpr const char* kAnswerKey = "liftkit/answer/";   // + rank: alive after a failure
constexpr const char* kFailedKey = "liftkit/failed/";   // + rank: that rank's own error

}  // namespace

DistributedEnv distributed_env_from_environment() {
  DistributedEnv env;
  env.world_size = env_int("WORLD_SIZE", 1, 65536, 1, false);
  if (env.world_size == 1) return env;
  env.rank = env_int("RANK", 0, env.world_size - 1, 0, true);
  env.local_rank = env_int("LOCAL_RANK", 0, env.world_size - 1, env.rank, false);
  const char* addr = std::getenv("MASTER_ADDR");
  if (addr == nullptr || *addr == '\0')
    throw UsageError("MASTER_ADDR is not set: a data-parallel process (WORLD_SIZE > 1) needs the address of "
                     "rank 0's machine (torchrun and docs/scaling.md set it)");
  env.master_addr = addr;
  env.master_port = env_int("MASTER_PORT", 1, 65535, 0, true);
  return env;
}

std::string resolve_backend(const std::string& requested, const torch::Device& device) {
  if (requested.empty()) return device.is_cuda() ? "nccl" : "gloo";
  if (requested != "gloo" && requested != "nccl")
    throw UsageError("--dist-backend " + requested + ": expected gloo or nccl");
  if (requested == "nccl" && !device.is_cuda())
    throw UsageError("--dist-backend nccl needs --device cuda (NCCL all-reduces GPU tensors); use gloo on the CPU");
  return requested;
}

struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroup> group;
};

namespace {

class PendingWork : public ProcessGroup::Pending {
 public:
  PendingWork(c10::intrusive_ptr<c10d::Work> work, ProcessGroup& group)
      : work_(std::move(work)), group_(group) {}
  void wait() override {
    try {
      work_->wait();
    } catch (const std::exception& e) {
      group_.fail("the gradient all-reduce", e);
    }
  }

 private:
  c10::intrusive_ptr<c10d::Work> work_;
  ProcessGroup& group_;
};

}  // namespace

ProcessGroup::ProcessGroup(const DistributedEnv& env, const std::string& backend, std::chrono::seconds timeout,
                           torch::Device device)
    : env_(env), backend_(backend), timeout_(timeout), device_(device), impl_(std::make_unique<Impl>()) {
  LIFTKIT_ASSERT(env.world_size > 1 && env.rank >= 0 && env.rank < env.world_size, "a data-parallel environment");
  const std::string where = fmt::format("{}:{}", env.master_addr, env.master_port);
  try {
    c10d::TCPStoreOptions options;
    options.port = static_cast<std::uint16_t>(env.master_port);
    options.isServer = env.rank == 0;
    options.numWorkers = static_cast<size_t>(env.world_size);
    options.waitWorkers = true;
    // Ranks start seconds apart (loading LibTorch and the data): joining gets at least a minute.
    options.timeout = std::max<std::chrono::milliseconds>(timeout, std::chrono::seconds(60));
    impl_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, options);
  } catch (const std::exception& e) {
    throw Error(fmt::format("rank {} of {}: cannot {} the job's TCPStore at {} (MASTER_ADDR:MASTER_PORT): {}",
                            env.rank, env.world_size, env.rank == 0 ? "host" : "reach", where,
                            first_line(e.what())));
  }
  try {
    if (backend == "gloo") {
      auto options = c10d::ProcessGroupGloo::Options::create(timeout);
      if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0')
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      else if (is_loopback(env.master_addr))
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      else
        options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      options->threads = 2;
      impl_->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, env.rank, env.world_size, options);
    } else {
#ifdef USE_C10D_NCCL
      auto options = c10d::ProcessGroupNCCL::Options::create();
      options->timeout = timeout;
      impl_->group = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, env.rank, env.world_size, options);
#else
      throw UsageError("--dist-backend nccl: the LibTorch this liftkit was built against has no NCCL (a CUDA "
                       "LibTorch distribution has it: configure with -DCMAKE_PREFIX_PATH=/path/to/libtorch); use "
                       "--dist-backend gloo");
#endif
    }
  } catch (const UsageError&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(fmt::format("rank {} of {}: cannot connect the {} process group (store at {}): {}", env.rank,
                            env.world_size, backend, where, first_line(e.what())));
  }
}

ProcessGroup::~ProcessGroup() = default;

namespace {

// NCCL reduces GPU tensors only: the small CPU tensors (loss sums, flags, text) go through
// `device` and back.
bool needs_staging(const std::string& backend, const torch::Tensor& t) { return backend == "nccl" && !t.is_cuda(); }

}  // namespace

void ProcessGroup::all_reduce_sum(torch::Tensor& t) {
  torch::Tensor work = needs_staging(backend_, t) ? t.to(device_) : t;
  std::vector<torch::Tensor> tensors{work};
  try {
    impl_->group->allreduce(tensors)->wait();
  } catch (const std::exception& e) {
    fail("an all-reduce", e);
  }
  if (!work.is_same(t)) t.copy_(work.cpu());
}

std::unique_ptr<ProcessGroup::Pending> ProcessGroup::all_reduce_sum_async(torch::Tensor& t) {
  std::vector<torch::Tensor> tensors{t};
  try {
    return std::make_unique<PendingWork>(impl_->group->allreduce(tensors), *this);
  } catch (const std::exception& e) {
    fail("starting an all-reduce", e);
  }
}

void ProcessGroup::broadcast_from_rank0(torch::Tensor& t) {
  torch::Tensor work = needs_staging(backend_, t) ? t.to(device_) : t;
  std::vector<torch::Tensor> tensors{work};
  try {
    impl_->group->broadcast(tensors)->wait();
  } catch (const std::exception& e) {
    fail("a broadcast from rank 0", e);
  }
  if (!work.is_same(t)) t.copy_(work.cpu());
}

std::string ProcessGroup::broadcast_text_from_rank0(const std::string& text) {
  torch::Tensor size = torch::tensor({static_cast<int64_t>(text.size())}, torch::kInt64);
  broadcast_from_rank0(size);
  torch::Tensor bytes = torch::zeros({size.item<int64_t>()}, torch::kUInt8);
  if (rank() == 0) std::copy(text.begin(), text.end(), bytes.data_ptr<uint8_t>());
  if (bytes.numel() > 0) broadcast_from_rank0(bytes);
  const auto* p = bytes.data_ptr<uint8_t>();
  return std::string(p, p + bytes.numel());
}

void ProcessGroup::barrier() {
  try {
    impl_->group->barrier()->wait();
  } catch (const std::exception& e) {
    fail("a barrier", e);
  }
}

void ProcessGroup::report_failure(const std::string& message) noexcept {
  if (failed_) return;  // a collective's failure: the peers see it themselves
  try {
    const std::string text = first_line(message);
    impl_->store->set(kFailedKey + std::to_string(rank()), std::vector<uint8_t>(text.begin(), text.end()));
  } catch (...) {
    // The store is gone too: the peers report the lost connection instead.
  }
}

void ProcessGroup::fail(const std::string& what, const std::exception& error) {
  failed_ = true;
  const std::string cause = first_line(error.what());
  // Roll call: every surviving rank answers; those that do not within a few seconds died or hang.
  const auto roll_call = std::min<std::chrono::milliseconds>(timeout_, std::chrono::seconds(5));
  std::vector<std::string> failed, silent;
  try {
    impl_->store->set(kAnswerKey + std::to_string(rank()), std::vector<uint8_t>{'1'});
    const auto deadline = std::chrono::steady_clock::now() + roll_call;
    std::vector<bool> answered(static_cast<size_t>(size()), false);
    while (true) {
      bool all = true;
      for (int r = 0; r < size(); ++r) {
        if (answered[static_cast<size_t>(r)]) continue;
        if (impl_->store->check({kFailedKey + std::to_string(r)})) {
          const auto bytes = impl_->store->get(kFailedKey + std::to_string(r));
          failed.push_back(fmt::format("rank {} failed: {}", r, std::string(bytes.begin(), bytes.end())));
          answered[static_cast<size_t>(r)] = true;
        } else if (impl_->store->check({kAnswerKey + std::to_string(r)})) {
          answered[static_cast<size_t>(r)] = true;
        } else {
          all = false;
        }
      }
      if (all || std::chrono::steady_clock::now() >= deadline) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    for (int r = 0; r < size(); ++r)
      if (!answered[static_cast<size_t>(r)]) silent.push_back(std::to_string(r));
  } catch (const std::exception&) {
    throw Error(fmt::format("rank {} of {}: {} failed and the job's store at {}:{} is gone: rank 0 (which "
                            "hosts it) died or stopped ({})",
                            rank(), size(), what, env_.master_addr, env_.master_port, cause));
  }
  std::string who;
  if (!failed.empty()) who = fmt::format("{}", fmt::join(failed, "; "));
  if (!silent.empty())
    who += fmt::format("{}rank{} {} stopped answering (died, or hangs for more than --dist-timeout {} s)",
                       who.empty() ? "" : "; ", silent.size() > 1 ? "s" : "", fmt::join(silent, ", "),
                       timeout_.count());
  if (who.empty()) who = "every rank still answers; the connection itself failed";
  throw Error(fmt::format("rank {} of {}: {} failed: {} ({})", rank(), size(), what, who, cause));
}

// ---- GradientAllReduce ---------------------------------------------------------------

GradientAllReduce::GradientAllReduce(const std::vector<torch::Tensor>& parameters, ProcessGroup& group,
                                     int64_t bucket_bytes)
    : group_(group) {
  for (const auto& p : parameters)
    if (p.requires_grad()) params_.push_back(p);
  bucket_of_.resize(params_.size());
  slot_of_.resize(params_.size());
  seen_.assign(params_.size(), false);
  // Reverse registration order: backward produces the last layer's gradients first.
  std::vector<size_t> current;
  int64_t bytes = 0;
  auto close = [&]() {
    if (current.empty()) return;
    Bucket b;
    int64_t numel = 0;
    for (size_t i : current) {
      b.offsets.push_back(numel);
      numel += params_[i].numel();
    }
    b.params = current;
    b.flat = torch::zeros({numel}, params_[current[0]].options().requires_grad(false));
    for (size_t k = 0; k < current.size(); ++k) {
      bucket_of_[current[k]] = buckets_.size();
      slot_of_[current[k]] = k;
    }
    buckets_.push_back(std::move(b));
    current.clear();
    bytes = 0;
  };
  for (size_t n = params_.size(); n-- > 0;) {
    const torch::Tensor& p = params_[n];
    if (!current.empty() && p.options().dtype() != params_[current[0]].options().dtype()) close();
    current.push_back(n);
    bytes += p.numel() * static_cast<int64_t>(p.element_size());
    if (bytes >= bucket_bytes) close();
  }
  close();
  for (size_t i = 0; i < params_.size(); ++i)
    hooks_.push_back(params_[i].register_hook([this, i](const torch::Tensor& grad) { on_gradient(i, grad); }));
}

// The model outlives this object (the trainer returns it): its hooks must not.
GradientAllReduce::~GradientAllReduce() {
  for (size_t i = 0; i < params_.size(); ++i) params_[i].remove_hook(static_cast<unsigned>(hooks_[i]));
}

int64_t GradientAllReduce::bytes_per_step() const {
  int64_t bytes = 0;
  for (const auto& b : buckets_) bytes += b.flat.numel() * static_cast<int64_t>(b.flat.element_size());
  return bytes;
}

void GradientAllReduce::begin(double weight) {
  weight_ = weight;
  active_ = true;
  next_launch_ = 0;
  std::fill(seen_.begin(), seen_.end(), false);
  for (auto& b : buckets_) {
    b.ready = 0;
    b.pending.reset();
  }
}

void GradientAllReduce::on_gradient(size_t param, const torch::Tensor& grad) {
  if (!active_) return;  // a backward outside a data-parallel step (tests, gradient checks)
  Bucket& b = buckets_[bucket_of_[param]];
  const size_t slot = slot_of_[param];
  torch::NoGradGuard no_grad;
  b.flat.narrow(0, b.offsets[slot], params_[param].numel()).view_as(grad).copy_(grad).mul_(weight_);
  if (!seen_[param]) {
    seen_[param] = true;
    ++b.ready;
  }
  launch_ready();
}

void GradientAllReduce::launch_ready() {
  while (next_launch_ < buckets_.size() &&
         buckets_[next_launch_].ready == static_cast<int64_t>(buckets_[next_launch_].params.size())) {
    Bucket& b = buckets_[next_launch_++];
    b.pending = group_.all_reduce_sum_async(b.flat);
  }
}

void GradientAllReduce::finish() {
  LIFTKIT_ASSERT(active_, "GradientAllReduce::finish() without begin()");
  active_ = false;
  torch::NoGradGuard no_grad;
  // A parameter that got no gradient this step contributes zeros, so every rank still
  // all-reduces every bucket, in the same order.
  for (size_t i = 0; i < params_.size(); ++i) {
    if (seen_[i]) continue;
    Bucket& b = buckets_[bucket_of_[i]];
    b.flat.narrow(0, b.offsets[slot_of_[i]], params_[i].numel()).zero_();
    seen_[i] = true;
    ++b.ready;
  }
  launch_ready();
  for (auto& b : buckets_) {
    b.pending->wait();
    b.pending.reset();
    for (size_t k = 0; k < b.params.size(); ++k) {
      torch::Tensor& p = params_[b.params[k]];
      const torch::Tensor reduced = b.flat.narrow(0, b.offsets[k], p.numel()).view_as(p);
      if (p.grad().defined())
        p.mutable_grad().copy_(reduced);
      else
        p.mutable_grad() = reduced.clone();
    }
  }
}

}  // namespace liftkit::train
