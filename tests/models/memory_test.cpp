// configure_cpu_memory (models/memory.h), which test_main.cpp calls as cli/main.cpp does:
// LibTorch's large CPU tensors are advised as transparent huge pages, and the CPU tensors'
// live bytes are counted.
#include <c10/core/CPUAllocator.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>

#include "models/memory.h"

namespace {

// The kernel's THP mode, e.g. "madvise" (the bracketed word of the sysfs file), or "".
std::string thp_mode() {
  std::ifstream in("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string line;
  std::getline(in, line);
  const auto open = line.find('['), close = line.find(']');
  return open == std::string::npos || close == std::string::npos ? "" : line.substr(open + 1, close - open - 1);
}

// The VmFlags of the mapping that holds address p, from /proc/self/smaps ("hg": advised
// MADV_HUGEPAGE), or "" when no mapping holds it.
std::string vm_flags_at(const void* p) {
  const auto addr = reinterpret_cast<uintptr_t>(p);
  std::ifstream in("/proc/self/smaps");
  std::string line;
  bool inside = false;
  while (std::getline(in, line)) {
    uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-') {
      inside = lo <= addr && addr < hi;
      continue;
    }
    if (inside && line.rfind("VmFlags:", 0) == 0) return line.substr(8);
  }
  return "";
}

bool has_flag(const std::string& flags, const std::string& flag) {
  std::istringstream words(flags);
  std::string w;
  while (words >> w)
    if (w == flag) return true;
  return false;
}

}  // namespace

TEST(CpuMemory, LargeTensorsGetHugePages) {
  const std::string mode = thp_mode();
  if (mode.empty() || mode == "never") GTEST_SKIP() << "transparent huge pages are off here (" << mode << ")";
  ASSERT_TRUE(liftkit::models::huge_pages_advised());
  const c10::Allocator* installed = c10::GetCPUAllocator();
  liftkit::models::configure_cpu_memory();  // a second call wraps nothing twice
  EXPECT_EQ(c10::GetCPUAllocator(), installed);
  const torch::Tensor big = torch::empty({int64_t{16} << 20});  // 64 MiB of float
  big.fill_(1.0f);
  // The block's whole 2 MiB pages are advised (its start shares a page with the heap before
  // it). Whether a page is then huge also depends on its history (memory an earlier test
  // touched keeps its 4 KiB pages), so the advice is what is checked here.
  const uintptr_t huge = uintptr_t{2} << 20;
  const uintptr_t page = (reinterpret_cast<uintptr_t>(big.data_ptr()) + huge - 1) / huge * huge;
  EXPECT_TRUE(has_flag(vm_flags_at(reinterpret_cast<const void*>(page)), "hg"))
      << vm_flags_at(reinterpret_cast<const void*>(page));
  EXPECT_TRUE(has_flag(vm_flags_at(reinterpret_cast<const void*>(page + 30 * huge)), "hg"));  // its last whole one
  EXPECT_EQ(big.sum().item<double>(), static_cast<double>(int64_t{16} << 20));
}

// cpu_tensor_memory counts each block from its allocation to its free: tensors large (the
// huge-page path) and small, the raw_allocate / raw_deallocate path, and the peak of two at once.
TEST(CpuMemory, TensorBytesAreCountedWhileLiveAndAtTheirPeak) {
  using liftkit::models::cpu_tensor_memory;
  const auto before = cpu_tensor_memory();
  const int64_t n = int64_t{16} << 20;  // floats: 64 MiB
  {
    const torch::Tensor a = torch::empty({n});
    const auto with_a = cpu_tensor_memory();
    EXPECT_GE(with_a.live_bytes - before.live_bytes, 4 * n);
    EXPECT_LT(with_a.live_bytes - before.live_bytes, 4 * n + 4096);  // malloc's rounding only
    EXPECT_GE(with_a.peak_bytes, with_a.live_bytes);
    {
      const torch::Tensor b = torch::empty({n});
      const torch::Tensor small = torch::empty({10});
      const auto with_all = cpu_tensor_memory();
      EXPECT_GE(with_all.live_bytes - with_a.live_bytes, 4 * n + 40);
      EXPECT_GE(with_all.peak_bytes, before.live_bytes + 8 * n + 40);
      const torch::Tensor view = b.narrow(0, 0, 100);  // a view allocates nothing
      EXPECT_EQ(cpu_tensor_memory().live_bytes, with_all.live_bytes);
    }
    EXPECT_EQ(cpu_tensor_memory().live_bytes, with_a.live_bytes);
  }
  const auto after = cpu_tensor_memory();
  EXPECT_EQ(after.live_bytes, before.live_bytes);
  EXPECT_GE(after.peak_bytes, before.live_bytes + 8 * n);  // the peak stays

  c10::Allocator* allocator = c10::GetCPUAllocator();
  void* raw = allocator->raw_allocate(size_t{1} << 20);
  EXPECT_GE(cpu_tensor_memory().live_bytes - before.live_bytes, int64_t{1} << 20);
  allocator->raw_deallocate(raw);
  EXPECT_EQ(cpu_tensor_memory().live_bytes, before.live_bytes);
}
