// How liftkit's processes hold CPU memory for training-sized tensors. cli/main.cpp and the
// models and export test mains call configure_cpu_memory() first thing.
#pragma once

#include <cstdint>

namespace liftkit::models {

// 1. Freed activation blocks (tens to hundreds of MB each) stay in the heap for the next
//    training step instead of going back to the kernel: a fresh mmap of a [9216, 1024] float
//    block costs ~60 ms of page faults, a reused one < 1 ms. glibc mmaps every block above
//    M_MMAP_THRESHOLD, which it caps at 32 MiB (a larger value is refused), so mmap is
//    switched off instead (M_MMAP_MAX 0) and the heap is never trimmed (a threshold of 1 GiB
//    still let videopose3d_243f, 3.5 GB at its peak, hand 0.4-1.3 GB back and fault it in
//    again on every step).
// 2. LibTorch's CPU blocks of 4 MiB or more are advised as transparent huge pages
//    (madvise MADV_HUGEPAGE on the block's whole 2 MiB pages, before the block's first
//    use). Streams through activations of hundreds of MB then cross a page (and miss the
//    TLB) 512 times less often: bench train runs gcn_attention_27f ~4% and videopose3d_243f
//    ~9% faster (docs/scaling.md, item 16). Where the kernel's THP mode is "never" the
//    advice does nothing; the system's setting (/sys/kernel/mm/transparent_hugepage) rules.
void configure_cpu_memory();

// Whether configure_cpu_memory() installed the huge-page advice in this process.
bool huge_pages_advised();

// LibTorch's CPU tensor storage allocated since configure_cpu_memory() (malloc's usable
// size of each block): the bytes live now and the most live at once. VmHWM also counts the
// code, the data set, other buffers (oneDNN's scratch, std containers) and the
// never-trimmed heap's free gaps, which move with the heap's layout: the same binary's
// bench train peak differs by up to ~14% with the binary's path (docs/scaling.md, "Where it
// stands (stop 41)"). This peak does not, so it is the one to compare code changes by.
struct CpuTensorMemory {
  int64_t live_bytes = 0;
  int64_t peak_bytes = 0;
};
CpuTensorMemory cpu_tensor_memory();

}  // namespace liftkit::models
