// Helpers shared by every GoogleTest suite: a fresh temporary directory per test, and the
// message of an expected exception. Torch-free.
#pragma once

#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <functional>
#include <string>
#include <system_error>

namespace liftkit::testing {

// A new, empty directory (mkdtemp under $TMPDIR or /tmp) unique to this object, removed
// with everything in it by the destructor. Tests running side by side never share one.
class ScopedTempDir {
 public:
  explicit ScopedTempDir(const std::string& label = "test") {
    std::string pattern = (std::filesystem::temp_directory_path() / ("liftkit_" + label + "_XXXXXX")).string();
    if (::mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed for " + pattern);
    path_ = pattern;
  }
  ~ScopedTempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScopedTempDir(const ScopedTempDir&) = delete;
  ScopedTempDir& operator=(const ScopedTempDir&) = delete;

  const std::filesystem::path& path() const { return path_; }
  std::string str() const { return path_.string(); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

// The message of the E that `f` throws. A test failure (and "") when f throws nothing or
// throws something else.
template <typename E>
std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw another exception type: " << e.what();
    return "";
  }
  ADD_FAILURE() << "threw nothing";
  return "";
}

}  // namespace liftkit::testing
