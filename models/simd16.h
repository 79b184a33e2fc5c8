// Private to models/: 16-lane vectors (GCC vector extensions) and the 16 x 16 transpose
// that the graph kernels (node_mixing.cpp) and the weight copies (conv_rows.cpp) share.
// In a LIFTKIT_SIMD_CLONES function they compile to AVX-512, AVX2 or SSE2 instructions.
#pragma once

#include <cstdint>
#include <type_traits>

namespace liftkit::models::detail {

// 16-lane vectors of T (unaligned, aliasing views, as GCC's own intrinsics headers load and
// store) and the index vectors of their two-source shuffles (__builtin_shuffle: lane i of
// the result is lane m[i] of x's lanes followed by y's).
template <typename T>
struct Simd16 {
  typedef T V __attribute__((vector_size(16 * sizeof(T)), aligned(sizeof(T)), may_alias));
  typedef std::conditional_t<sizeof(T) == 4, int32_t, int64_t> I;
  typedef I M __attribute__((vector_size(16 * sizeof(T))));
};

// The 16 x 16 matrix in x[0..15] (x[r] its row r) transposed in place: four stages of
// shuffles, stage k swapping bit k of the row index with bit k of the column index (16
// shuffles a stage, where moving the elements one by one takes 256 loads and stores).
template <typename T>
__attribute__((always_inline)) inline void transpose16(typename Simd16<T>::V* x) {
  typedef typename Simd16<T>::M M;
  const M lo[4] = {{0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30},
                   {0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29},
                   {0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27},
                   {0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23}};
  const M hi[4] = {{1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31},
                   {2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31},
                   {4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31},
                   {8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31}};
  for (int k = 0; k < 4; ++k) {
    const int bit = 1 << k;
    for (int r = 0; r < 16; ++r) {
      if (r & bit) continue;
      const typename Simd16<T>::V a = x[r], b = x[r | bit];
      x[r] = __builtin_shuffle(a, b, lo[k]);
      x[r | bit] = __builtin_shuffle(a, b, hi[k]);
    }
  }
}

}  // namespace liftkit::models::detail
