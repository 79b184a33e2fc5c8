// For tests that edit bytes inside a checkpoint to reach liftkit's own checks (tensor and
// config checksums): recomputes every zip entry's CRC-32 in the local headers and the
// central directory, so the archive check (core/zip_check.h), which any edit trips first,
// lets the edit through. Stored and deflated entries; no zip64 (test checkpoints are small).
#pragma once

#include <zlib.h>

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace liftkit::testing {

inline uint32_t zip_u32(const std::string& b, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return v;
}
inline uint32_t zip_u16(const std::string& b, size_t at) {
  return static_cast<unsigned char>(b[at]) | (static_cast<uint32_t>(static_cast<unsigned char>(b[at + 1])) << 8);
}
inline void zip_put32(std::string& b, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + static_cast<size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xFF);
}

inline void reseal_zip(std::string& b) {
  const size_t eocd = b.rfind(std::string("PK\x05\x06", 4));
  if (eocd == std::string::npos) throw std::runtime_error("reseal_zip: no end-of-central-directory record");
  const uint32_t entries = zip_u16(b, eocd + 10);
  size_t p = zip_u32(b, eocd + 16);
  for (uint32_t k = 0; k < entries; ++k) {
    const uint32_t method = zip_u16(b, p + 10), size = zip_u32(b, p + 20), usize = zip_u32(b, p + 24);
    const size_t local = zip_u32(b, p + 42);
    const size_t data = local + 30 + zip_u16(b, local + 26) + zip_u16(b, local + 28);
    uLong crc = crc32(0L, Z_NULL, 0);
    if (method == 0) {
      crc = crc32(crc, reinterpret_cast<const Bytef*>(b.data() + data), size);
    } else {
      std::vector<Bytef> out(usize + 1);
      z_stream z{};
      inflateInit2(&z, -MAX_WBITS);
      z.next_in = reinterpret_cast<Bytef*>(&b[data]);
      z.avail_in = size;
      z.next_out = out.data();
      z.avail_out = static_cast<uInt>(out.size());
      inflate(&z, Z_FINISH);
      crc = crc32(crc, out.data(), static_cast<uInt>(z.total_out));
      inflateEnd(&z);
    }
    zip_put32(b, p + 16, static_cast<uint32_t>(crc));
    zip_put32(b, local + 14, static_cast<uint32_t>(crc));
    p += 46 + zip_u16(b, p + 28) + zip_u16(b, p + 30) + zip_u16(b, p + 32);
  }
}

}  // namespace liftkit::testing
