// configure_cpu_memory (models/memory.h), which test_main.cpp calls as cli/main.cpp does:
// LibTorch's large CPU tensors are advised as transparent huge pages.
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
