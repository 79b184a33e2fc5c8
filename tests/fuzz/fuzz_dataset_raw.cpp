// The liftkit-pose reader on raw file bytes (read_dataset on a temp file holding the input).
// libhdf5 1.10 itself crashes on some corrupt files (which liftkit cannot fix); fuzz_dataset
// is the structure-aware target. Seeds are valid files, so mutations start from real layouts.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "data/dataset.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path =
      (std::filesystem::temp_directory_path() / ("liftkit-fuzz-raw-" + std::to_string(getpid()) + ".h5")).string();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size > 0 && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  fuzz::accepts([&] { data::read_dataset(path); });
  std::remove(path.c_str());
  return 0;
}
