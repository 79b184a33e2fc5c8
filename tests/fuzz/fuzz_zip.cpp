// The checkpoint archive check every checkpoint reader runs first (core/zip_check.h
// verify_zip_archive): arbitrary bytes as a file must be accepted or refused through
// liftkit::Error, never read outside the file or allocate beyond its size.
#include <unistd.h>

#include <cstdio>
#include <string>

#include "core/zip_check.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = [] {
    const char* tmp = std::getenv("TMPDIR");
    return std::string(tmp ? tmp : "/tmp") + "/liftkit-fuzz-zip-" + std::to_string(::getpid()) + ".pt";
  }();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  fuzz::accepts([&] { core::verify_zip_archive(path, "a liftkit checkpoint"); });
  std::remove(path.c_str());
  return 0;
}
