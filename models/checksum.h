// The 64-bit checksum checkpoints carry (models/checkpoint.cpp for the model config and
// weights, train/checkpoint.cpp for the optimizer and training state).
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace liftkit::models {

// 64 bits over 8-byte words (the tail zero-padded): each step (xor a word, multiply by an
// odd constant, rotate) is a bijection of the state, so a change in one word always changes
// the result; about 2 GB/s, a few ms for a published 17M-parameter model.
class Checksum {
 public:
  void add_bytes(const void* data, size_t bytes) {
    const auto* p = static_cast<const unsigned char*>(data);
    add_word(bytes);
    for (; bytes >= 8; p += 8, bytes -= 8) {
      uint64_t w;
      std::memcpy(&w, p, 8);
      add_word(w);
    }
    if (bytes) {
      uint64_t w = 0;
      std::memcpy(&w, p, bytes);
      add_word(w);
    }
  }
  void add(const std::string& s) { add_bytes(s.data(), s.size()); }
  void add(int64_t v) { add_bytes(&v, sizeof v); }
  void add(double v) { add_bytes(&v, sizeof v); }
  void add(bool v) { add(int64_t{v}); }
  void add(const std::vector<int64_t>& v) { add_bytes(v.data(), v.size() * sizeof(int64_t)); }
  void add(const std::vector<int>& v) { add(std::vector<int64_t>(v.begin(), v.end())); }
  void add(const std::vector<double>& v) { add_bytes(v.data(), v.size() * sizeof(double)); }
  // Dtype, shape and bytes of a tensor (copied to a contiguous CPU tensor if need be);
  // "undefined" for an undefined one.
  void add(const torch::Tensor& t) {
    if (!t.defined()) return add(std::string("undefined"));
    add(int64_t{static_cast<int8_t>(t.scalar_type())});
    add(t.sizes().vec());
    const torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
    add_bytes(c.data_ptr(), static_cast<size_t>(c.numel()) * c.element_size());
  }
  // A named tensor: the name, then the tensor.
  void add(const std::string& name, const torch::Tensor& t) {
    add(name);
    add(t);
  }
  int64_t value() const { return static_cast<int64_t>(state_); }

 private:
  void add_word(uint64_t w) {
    state_ = (state_ ^ w) * 0x9E3779B97F4A7C15ull;
    state_ = (state_ << 29) | (state_ >> 35);
  }
  uint64_t state_ = 0xCBF29CE484222325ull;
};

}  // namespace liftkit::models
