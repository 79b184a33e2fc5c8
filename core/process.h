// Running helper programs (node for ONNX Runtime, python3 for PyTorch pickles) and the
// temporary directories they work in. Torch-free.
#pragma once

#include <string>
#include <vector>

namespace liftkit::core {

// A fresh directory under $TMPDIR (or /tmp), removed with everything in it on destruction.
class TempDir {
 public:
  explicit TempDir(const std::string& prefix);
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// `s` as one single-quoted POSIX shell word.
std::string shell_quoted(const std::string& s);

struct CommandResult {
  int exit_code = 0;  // the program's exit status, or 128 + the signal that ended it
  std::string out;    // everything it wrote to stdout
  std::string err;    // everything it wrote to stderr
};

// Runs argv[0] (looked up on PATH) with the other words as its arguments, each passed as it
// is (no shell expansion), and waits for it. Throws liftkit::Error only when it cannot be
// started; a failing program is a CommandResult with a non-zero exit_code.
CommandResult run_command(const std::vector<std::string>& argv);

}  // namespace liftkit::core
