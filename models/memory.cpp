// configure_cpu_memory (memory.h): heap policy and huge pages for LibTorch's CPU tensors.
#include "models/memory.h"

#include <c10/core/CPUAllocator.h>
#include <malloc.h>
#include <sys/mman.h>

#include <atomic>
#include <cstddef>
#include <cstdint>

namespace liftkit::models {
namespace {

constexpr uintptr_t kHugePage = uintptr_t{2} << 20;
constexpr size_t kAdviseFrom = size_t{4} << 20;

// The bytes of the blocks below that are live, and the most at once.
std::atomic<int64_t> g_live{0}, g_peak{0};
// The base allocator's deleter, which the counting one ends in; nullptr: nothing is counted.
c10::DeleterFnPtr g_base_deleter = nullptr;

void count_free(void* p) {
  if (p) g_live.fetch_sub(static_cast<int64_t>(malloc_usable_size(p)), std::memory_order_relaxed);
  g_base_deleter(p);
}

// LibTorch's CPU allocator, with each large block's whole 2 MiB pages advised before the
// block's first use, and the live bytes counted (cpu_tensor_memory). Nothing is recorded per
// block (an allocation here would sit among the heap's blocks for good and fragment it): a
// block that reuses advised memory repeats the advice, which costs one system call, and a
// block's size at its free is malloc_usable_size's, as at its allocation. That needs the
// base's blocks to be malloc's own with a plain deleter (c10's default CPU allocator:
// posix_memalign, the block as its own context); otherwise nothing is counted.
class HugePageAllocator final : public c10::Allocator {
 public:
  explicit HugePageAllocator(c10::Allocator* base) : base_(base) { g_base_deleter = base->raw_deleter(); }

  c10::DataPtr allocate(size_t n) const override {
    c10::DataPtr block = base_->allocate(n);
    if (n >= kAdviseFrom) {
      const uintptr_t begin = reinterpret_cast<uintptr_t>(block.get());
      const uintptr_t first = (begin + kHugePage - 1) / kHugePage * kHugePage;
      const uintptr_t last = (begin + n) / kHugePage * kHugePage;
      // Advice is a hint: an error (EINVAL where THP is not built in) leaves 4 KiB pages.
      if (last > first) madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
    }
    void* p = block.get();
    if (!g_base_deleter || p == nullptr || block.get_context() != p || block.get_deleter() != g_base_deleter)
      return block;
    const auto size = static_cast<int64_t>(malloc_usable_size(p));
    const int64_t live = g_live.fetch_add(size, std::memory_order_relaxed) + size;
    int64_t peak = g_peak.load(std::memory_order_relaxed);
    while (live > peak && !g_peak.compare_exchange_weak(peak, live, std::memory_order_relaxed)) {
    }
    block.release_context();
    return c10::DataPtr(p, p, &count_free, block.device());
  }
  c10::DeleterFnPtr raw_deleter() const override { return g_base_deleter ? &count_free : base_->raw_deleter(); }

 private:
  c10::Allocator* base_;
};

bool g_advised = false;

}  // namespace

void configure_cpu_memory() {
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, -1);
  if (g_advised) return;
  // Owned by c10 from here on (SetCPUAllocator's contract); priority above the default's.
  c10::SetCPUAllocator(new HugePageAllocator(c10::GetDefaultCPUAllocator()), /*priority=*/1);
  g_advised = true;
}

bool huge_pages_advised() { return g_advised; }

CpuTensorMemory cpu_tensor_memory() {
  return {g_live.load(std::memory_order_relaxed), g_peak.load(std::memory_order_relaxed)};
}

}  // namespace liftkit::models
