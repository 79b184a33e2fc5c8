// configure_cpu_memory (memory.h): heap policy and huge pages for LibTorch's CPU tensors.
#include "models/memory.h"

#include <c10/core/CPUAllocator.h>
#include <malloc.h>
#include <sys/mman.h>

#include <cstddef>
#include <cstdint>

namespace liftkit::models {
namespace {

constexpr uintptr_t kHugePage = uintptr_t{2} << 20;
constexpr size_t kAdviseFrom = size_t{4} << 20;

// LibTorch's CPU allocator, with each large block's whole 2 MiB pages advised before the
// block's first use. Nothing is recorded (an allocation here would sit among the heap's
// blocks for good and fragment it): a block that reuses advised memory repeats the advice,
// which costs one system call.
class HugePageAllocator final : public c10::Allocator {
 public:
  explicit HugePageAllocator(c10::Allocator* base) : base_(base) {}

  c10::DataPtr allocate(size_t n) const override {
    c10::DataPtr block = base_->allocate(n);
    if (n >= kAdviseFrom) {
      const uintptr_t begin = reinterpret_cast<uintptr_t>(block.get());
      const uintptr_t first = (begin + kHugePage - 1) / kHugePage * kHugePage;
      const uintptr_t last = (begin + n) / kHugePage * kHugePage;
      // Advice is a hint: an error (EINVAL where THP is not built in) leaves 4 KiB pages.
      if (last > first) madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
    }
    return block;
  }
  c10::DeleterFnPtr raw_deleter() const override { return base_->raw_deleter(); }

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

}  // namespace liftkit::models
