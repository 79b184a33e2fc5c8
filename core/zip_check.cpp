#include "core/zip_check.h"

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <vector>

#include "core/error.h"

namespace liftkit::core {
namespace {

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

uint64_t le(const unsigned char* p, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

class Archive {
 public:
  Archive(const std::string& path, const std::string& what) : path_(path), what_(what) {
    file_.reset(std::fopen(path.c_str(), "rb"));
    if (!file_) fail("cannot open");
    if (std::fseek(file_.get(), 0, SEEK_END) != 0) fail("cannot seek");
    const long end = std::ftell(file_.get());
    if (end < 0) fail("cannot tell its size");
    size_ = static_cast<uint64_t>(end);
  }

  [[noreturn]] void fail(const std::string& why) const {
    throw Error(path_ + ": " + why + "; expected " + what_ + ", a zip archive (is the file truncated, or another "
                "kind of file?)");
  }

  std::vector<unsigned char> read(uint64_t offset, uint64_t bytes) const {
    if (offset > size_ || bytes > size_ - offset) fail("an archive record lies outside the file");
    std::vector<unsigned char> out(static_cast<size_t>(bytes));
    if (std::fseek(file_.get(), static_cast<long>(offset), SEEK_SET) != 0 ||
        std::fread(out.data(), 1, out.size(), file_.get()) != out.size())
      fail("cannot read");
    return out;
  }

  uint32_t crc(uint64_t offset, uint64_t bytes) const {
    if (offset > size_ || bytes > size_ - offset) fail("an archive entry's data lies outside the file");
    if (std::fseek(file_.get(), static_cast<long>(offset), SEEK_SET) != 0) fail("cannot seek");
    uLong c = crc32(0L, Z_NULL, 0);
    std::vector<unsigned char> buffer(1 << 20);
    while (bytes > 0) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(bytes, buffer.size()));
      if (std::fread(buffer.data(), 1, n, file_.get()) != n) fail("cannot read");
      c = crc32(c, buffer.data(), static_cast<uInt>(n));
      bytes -= n;
    }
    return static_cast<uint32_t>(c);
  }

  // CRC-32 of a deflated entry's inflated bytes (raw deflate, as zip stores it); nullopt
  // when the data does not inflate to `expected` bytes.
  std::optional<uint32_t> inflated_crc(uint64_t offset, uint64_t bytes, uint64_t expected) const {
    if (offset > size_ || bytes > size_ - offset) fail("an archive entry's data lies outside the file");
    if (std::fseek(file_.get(), static_cast<long>(offset), SEEK_SET) != 0) fail("cannot seek");
    z_stream z{};
    if (inflateInit2(&z, -MAX_WBITS) != Z_OK) fail("cannot start zlib");
    std::vector<unsigned char> in(1 << 16), out(1 << 16);
    uLong c = crc32(0L, Z_NULL, 0);
    uint64_t produced = 0;
    int status = Z_OK;
    while (status != Z_STREAM_END) {
      if (z.avail_in == 0) {
        const size_t n = static_cast<size_t>(std::min<uint64_t>(bytes, in.size()));
        if (n == 0) break;  // the data ended before the stream did
        if (std::fread(in.data(), 1, n, file_.get()) != n) {
          inflateEnd(&z);
          fail("cannot read");
        }
        bytes -= n;
        z.next_in = in.data();
        z.avail_in = static_cast<uInt>(n);
      }
      z.next_out = out.data();
      z.avail_out = static_cast<uInt>(out.size());
      status = inflate(&z, Z_NO_FLUSH);
      if (status != Z_OK && status != Z_STREAM_END) break;
      const size_t got = out.size() - z.avail_out;
      c = crc32(c, out.data(), static_cast<uInt>(got));
      produced += got;
    }
    inflateEnd(&z);
    if (status != Z_STREAM_END || produced != expected) return std::nullopt;
    return static_cast<uint32_t>(c);
  }

  uint64_t size() const { return size_; }

 private:
  std::string path_, what_;
  File file_;
  uint64_t size_ = 0;
};

}  // namespace

void verify_zip_archive(const std::string& path, const std::string& what) {
  const Archive zip(path, what);
  // The end-of-central-directory record: 22 bytes plus a comment of up to 64 KiB, at the end.
  const uint64_t tail = std::min<uint64_t>(zip.size(), 22 + 65535);
  const std::vector<unsigned char> end = zip.read(zip.size() - tail, tail);
  int64_t eocd = -1;
  for (int64_t i = static_cast<int64_t>(end.size()) - 22; i >= 0; --i)
    if (le(&end[static_cast<size_t>(i)], 4) == 0x06054b50) {
      eocd = i;
      break;
    }
  if (eocd < 0) zip.fail("no zip end-of-central-directory record");
  const unsigned char* e = &end[static_cast<size_t>(eocd)];
  uint64_t entries = le(e + 10, 2), cd_size = le(e + 12, 4), cd_offset = le(e + 16, 4);
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_offset == 0xFFFFFFFF) {
    // Zip64: the locator (20 bytes) just before the record points at the zip64 record.
    const uint64_t at = zip.size() - tail + static_cast<uint64_t>(eocd);
    if (at < 20) zip.fail("a zip64 archive without its locator");
    const std::vector<unsigned char> locator = zip.read(at - 20, 20);
    if (le(locator.data(), 4) != 0x07064b50) zip.fail("a zip64 archive without its locator");
    const std::vector<unsigned char> z = zip.read(le(locator.data() + 8, 8), 56);
    if (le(z.data(), 4) != 0x06064b50) zip.fail("a damaged zip64 end-of-central-directory record");
    entries = le(z.data() + 32, 8), cd_size = le(z.data() + 40, 8), cd_offset = le(z.data() + 48, 8);
  }
  const std::vector<unsigned char> cd = zip.read(cd_offset, cd_size);
  size_t p = 0;
  for (uint64_t k = 0; k < entries; ++k) {
    if (p + 46 > cd.size() || le(&cd[p], 4) != 0x02014b50) zip.fail("a damaged zip central directory");
    const unsigned char* h = &cd[p];
    const uint64_t method = le(h + 10, 2), crc = le(h + 16, 4), name_len = le(h + 28, 2), extra_len = le(h + 30, 2),
                   comment_len = le(h + 32, 2);
    uint64_t compressed = le(h + 20, 4), uncompressed = le(h + 24, 4), local = le(h + 42, 4);
    if (p + 46 + name_len + extra_len + comment_len > cd.size()) zip.fail("a damaged zip central directory");
    const std::string name(reinterpret_cast<const char*>(h + 46), static_cast<size_t>(name_len));
    // Zip64 sizes and offset: the 0x0001 extra field holds those that are 0xFFFFFFFF, in order.
    for (uint64_t x = 0; x + 4 <= extra_len;) {
      const unsigned char* f = h + 46 + name_len + x;
      const uint64_t id = le(f, 2), len = le(f + 2, 2);
      if (x + 4 + len > extra_len) break;
      if (id == 0x0001) {
        uint64_t q = 4;
        for (uint64_t* v : {&uncompressed, &compressed, &local})
          if (*v == 0xFFFFFFFF && q + 8 <= 4 + len) *v = le(f + q, 8), q += 8;
      }
      x += 4 + len;
    }
    if (method != 0 && method != 8)
      zip.fail("archive entry '" + name + "' uses compression method " + std::to_string(method) +
               " (zip's stored and deflated entries are read)");
    if (method == 0 && compressed != uncompressed) zip.fail("archive entry '" + name + "' has inconsistent sizes");
    const std::vector<unsigned char> lh = zip.read(local, 30);
    if (le(lh.data(), 4) != 0x04034b50) zip.fail("archive entry '" + name + "' has no local header");
    const std::vector<unsigned char> local_name = zip.read(local + 30, le(lh.data() + 26, 2));
    if (std::string(local_name.begin(), local_name.end()) != name)
      zip.fail("archive entry '" + name + "' has another name in its local header");
    const uint64_t data = local + 30 + le(lh.data() + 26, 2) + le(lh.data() + 28, 2);
    const std::optional<uint32_t> actual =
        method == 0 ? std::optional<uint32_t>(zip.crc(data, compressed)) : zip.inflated_crc(data, compressed, uncompressed);
    if (actual != crc)
      throw Error(path + ": damaged: the CRC-32 of archive entry '" + name +
                  "' does not match its data; expected " + what + " (restore the file from a copy)");
    p += 46 + name_len + extra_len + comment_len;
  }
}

}  // namespace liftkit::core
