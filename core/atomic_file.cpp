// Temp-file-then-rename writes with fsync of the file and of its directory (see atomic_file.h).
#include "core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/error.h"

namespace liftkit::core {

AtomicFile::AtomicFile(std::string path)
    : path_(std::move(path)), temp_path_(temp_path_beside(path_)) {
  fd_ = ::open(temp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0)
    throw Error(path_ + ": cannot create temporary file '" + temp_path_ +
                "': " + std::strerror(errno) + " (does the directory exist, and is it writable?)");
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) ::close(fd_);
  if (!committed_) ::unlink(temp_path_.c_str());
}

bool AtomicFile::write(const void* data, size_t bytes) {
  if (!error_.empty()) return false;
  const char* p = static_cast<const char*>(data);
  while (bytes > 0) {
    const ssize_t n = ::write(fd_, p, bytes);
    if (n < 0) {
      if (errno == EINTR) continue;
      error_ = std::strerror(errno);
      return false;
    }
    p += n;
    bytes -= static_cast<size_t>(n);
  }
  return true;
}

void AtomicFile::commit() {
  LIFTKIT_ASSERT(!committed_ && fd_ >= 0, "commit() once");
  auto fail = [this](const std::string& what) {
    ::close(fd_);
    fd_ = -1;
    ::unlink(temp_path_.c_str());
    throw Error(path_ + ": cannot write: " + what + " (the previous file, if any, is unchanged)");
  };
  if (!error_.empty()) fail(error_);
  if (::fsync(fd_) != 0) fail(std::strerror(errno));
  if (::close(fd_) != 0) {
    fd_ = -1;
    fail(std::strerror(errno));
  }
  fd_ = -1;
  if (::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    ::unlink(temp_path_.c_str());
    throw Error(path_ + ": cannot rename " + temp_path_ + " over it: " + why);
  }
  committed_ = true;
  // Make the rename itself durable; a failure here loses nothing already on disk.
  const size_t slash = path_.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path_.substr(0, slash));
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
}

std::string temp_path_beside(const std::string& path) {
  return path + ".tmp-" + std::to_string(::getpid());
}

bool same_file(const std::string& a, const std::string& b) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(a, ec) && fs::exists(b, ec)) {
    const bool same = fs::equivalent(a, b, ec);
    if (!ec) return same;
  }
  const fs::path pa = fs::weakly_canonical(fs::absolute(a, ec), ec);
  const fs::path pb = fs::weakly_canonical(fs::absolute(b, ec), ec);
  return !pa.empty() && pa == pb;
}

void write_text_atomically(const std::string& path, const std::string& text) {
  AtomicFile file(path);
  file.write(text.data(), text.size());
  file.commit();
}

}  // namespace liftkit::core
