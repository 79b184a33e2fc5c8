// Shared by the libFuzzer targets: bad input must be refused through liftkit::Error (caught
// here); anything else escaping a target (InternalError, std::bad_alloc, std::out_of_range,
// ...) is a bug, and so is an invariant the target checks itself (check()).
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "core/error.h"

namespace liftkit::fuzz {

inline std::string text_of(const uint8_t* data, size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

// A property the target checks on accepted input; a failure aborts (libFuzzer saves the input).
inline void check(bool ok, const char* what, const std::string& detail = "") {
  if (ok) return;
  std::fprintf(stderr, "liftkit fuzz: property failed: %s\n%s\n", what, detail.c_str());
  std::abort();
}

// Runs `body`; liftkit::Error (and UsageError) is a clean refusal. InternalError and every
// other exception are left to escape: libFuzzer reports them as a crash (uncaught exception).
template <class F>
bool accepts(F&& body) {
  try {
    body();
    return true;
  } catch (const liftkit::Error&) {
    return false;
  }
}

}  // namespace liftkit::fuzz
