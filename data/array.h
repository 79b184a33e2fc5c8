// A dense, row-major float array with a shape: the in-memory form of one HDF5 dataset.
// Kept torch-free so the data library compiles fast and has no LibTorch dependency.
#pragma once

#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

namespace liftkit::data {

struct FloatArray {
  std::vector<int64_t> shape;  // e.g. [C, T, J, 2]
  std::vector<float> values;   // row-major, size == product(shape)

  FloatArray() = default;
  explicit FloatArray(std::vector<int64_t> shape_, float fill = 0.0f)
      : shape(std::move(shape_)), values(static_cast<size_t>(numel_of(shape)), fill) {}

  static int64_t numel_of(const std::vector<int64_t>& s) {
    return std::accumulate(s.begin(), s.end(), int64_t{1}, std::multiplies<int64_t>());
  }
  int64_t numel() const { return numel_of(shape); }
  int64_t rank() const { return static_cast<int64_t>(shape.size()); }
  int64_t dim(size_t i) const { return shape.at(i); }
  bool empty() const { return shape.empty(); }
  float* data() { return values.data(); }
  const float* data() const { return values.data(); }
};

// "[3, 100, 17, 2]"
std::string shape_string(const std::vector<int64_t>& shape);

}  // namespace liftkit::data
