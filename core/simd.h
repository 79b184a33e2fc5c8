// LIFTKIT_SIMD_CLONES: a hand-written CPU kernel compiled for AVX-512, AVX2 and baseline
// x86-64 (SSE2), the best picked at load time by CPU feature (GCC's target_clones). The
// project builds without -march, so a loop without this stays SSE2. The AVX-512 clone is
// x86-64-v4 (F, BW, DQ, VL, CD: every AVX-512 CPU but Xeon Phi): with F alone GCC has no
// 512-bit 16-bit packs and blends, and kept the bf16 kernels' loops at 256 bits (their BN
// ran 1.8-2x slower than with BW, docs/scaling.md item 22). Kernel loops must be
// written without branches (selects only), else GCC will not vectorise them; a loop with
// std::sqrt also needs its file compiled with -fno-math-errno (train/CMakeLists.txt).
#pragma once

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define LIFTKIT_SIMD_CLONES __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#else
#define LIFTKIT_SIMD_CLONES
#endif

// LIFTKIT_IVDEP before a loop: its iterations carry no dependences through memory, so GCC
// vectorises it without runtime alias checks. Without it GCC left most of the fused BN's
// input-gradient pass over a block of rows scalar (fused_bn.cpp: 27 zmm instructions in
// its AVX-512 clone against 139). Clang does not know the pragma (-Wunknown-pragmas).
#if defined(__GNUC__) && !defined(__clang__)
#define LIFTKIT_IVDEP _Pragma("GCC ivdep")
#else
#define LIFTKIT_IVDEP
#endif
