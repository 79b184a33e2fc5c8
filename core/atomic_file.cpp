// Temp-file-then-rename writes with fsync of the file and of its directory, hard-link copies,
// no-replace renames (see atomic_file.h).
#include "core/atomic_file.h"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>  // renameat2, RENAME_NOREPLACE (glibc >= 2.28)
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/fault_injection.h"

namespace liftkit::core {
namespace {

// LIFTKIT_TEST_CRASH_AT, parsed once (fault_injection.h).
struct FaultPlan {
  bool active = false;      // the variable is set
  bool count_only = false;  // "count": report the totals at exit
  int op = -1;              // FaultOp of "op:N", else -1 (a named point)
  int64_t at = 0;           // N
  std::string name;         // the whole value, for crash_point
};

constexpr const char* kOpNames[] = {"write", "fsync", "rename", "link"};
std::atomic<int64_t> g_calls[4];

void report_counts() {
  std::fprintf(stderr, "liftkit fault points: write=%lld fsync=%lld rename=%lld link=%lld\n",
               static_cast<long long>(g_calls[0].load()), static_cast<long long>(g_calls[1].load()),
               static_cast<long long>(g_calls[2].load()), static_cast<long long>(g_calls[3].load()));
}

FaultPlan parse_fault_plan() {
  FaultPlan plan;
  const char* value = std::getenv("LIFTKIT_TEST_CRASH_AT");
  if (value == nullptr || *value == '\0') return plan;
  plan.active = true;
  plan.name = value;
  if (plan.name == "count") {
    plan.count_only = true;
    std::atexit(report_counts);
    return plan;
  }
  const size_t colon = plan.name.find(':');
  if (colon == std::string::npos) return plan;  // a named crash_point
  const std::string op = plan.name.substr(0, colon), n = plan.name.substr(colon + 1);
  for (int i = 0; i < 4; ++i)
    if (op == kOpNames[i]) plan.op = i;
  char* end = nullptr;
  const long long at = n.empty() ? 0 : std::strtoll(n.c_str(), &end, 10);
  if (plan.op < 0 || at < 1 || end == nullptr || *end != '\0') {
    std::fprintf(stderr, "LIFTKIT_TEST_CRASH_AT=%s: expected write:N, fsync:N, rename:N, link:N (N >= 1), "
                         "count, or a named point such as after_last_pt\n", value);
    ::_exit(2);
  }
  plan.at = at;
  return plan;
}

const FaultPlan& fault_plan() {
  static const FaultPlan plan = parse_fault_plan();
  return plan;
}

}  // namespace

void fault_point(FaultOp op) {
  const FaultPlan& plan = fault_plan();
  if (!plan.active) return;
  const int i = static_cast<int>(op);
  const int64_t n = ++g_calls[i];
  if (plan.op == i && n == plan.at) ::_exit(137);
}

void crash_point(const char* name) {
  const FaultPlan& plan = fault_plan();
  if (plan.active && plan.op < 0 && !plan.count_only && plan.name == name) ::_exit(137);
}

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
  fault_point(FaultOp::Write);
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
  fault_point(FaultOp::Fsync);
  if (::fsync(fd_) != 0) fail(std::strerror(errno));
  if (::close(fd_) != 0) {
    fd_ = -1;
    fail(std::strerror(errno));
  }
  fd_ = -1;
  fault_point(FaultOp::Rename);
  if (::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    ::unlink(temp_path_.c_str());
    throw Error(path_ + ": cannot rename " + temp_path_ + " over it: " + why);
  }
  committed_ = true;
  // Make the rename itself durable; a failure here loses nothing already on disk.
  const size_t slash = path_.find_last_of('/');
  sync_directory(slash == std::string::npos ? "." : (slash == 0 ? "/" : path_.substr(0, slash)));
}

std::string temp_path_beside(const std::string& path) {
  return path + ".tmp-" + std::to_string(::getpid());
}

void remove_stale_temp_files(const std::string& dir, std::ostream& out, const std::string& name) {
  namespace fs = std::filesystem;
  std::error_code ec;
  std::vector<fs::path> stale;
  for (const auto& entry : fs::directory_iterator(dir.empty() ? "." : dir, ec)) {
    const std::string file = entry.path().filename().string();
    const size_t at = file.rfind(".tmp-");
    if (at == std::string::npos || (!name.empty() && file.compare(0, at, name) != 0) ||
        (!name.empty() && at != name.size()))
      continue;
    const std::string digits = file.substr(at + 5);
    if (digits.empty() || digits.size() > 9 || digits.find_first_not_of("0123456789") != std::string::npos)
      continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    if (pid == ::getpid()) continue;
    if (pid > 0 && (::kill(pid, 0) == 0 || errno == EPERM)) continue;  // still running
    stale.push_back(entry.path());
  }
  for (const auto& path : stale) {
    const bool directory = fs::is_directory(fs::symlink_status(path, ec));
    if (fs::remove_all(path, ec) > 0 && !ec)
      out << "removed " << path.string() << ": a temporary " << (directory ? "directory" : "file")
          << " left by a process that is no longer running\n";
  }
}

void write_text_atomically(const std::string& path, const std::string& text) {
  AtomicFile file(path);
  file.write(text.data(), text.size());
  file.commit();
}

void sync_directory(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd >= 0) {
    fault_point(FaultOp::Fsync);
    ::fsync(fd);
    ::close(fd);
  }
}

void publish_copy(const std::string& src, const std::string& dst) {
  const std::string temp = temp_path_beside(dst);
  ::unlink(temp.c_str());
  fault_point(FaultOp::Link);
  if (::link(src.c_str(), temp.c_str()) == 0) {
    fault_point(FaultOp::Rename);
    if (::rename(temp.c_str(), dst.c_str()) == 0) return;
    const std::string why = std::strerror(errno);
    ::unlink(temp.c_str());
    throw Error(dst + ": cannot rename " + temp + " over it: " + why);
  }
  // No hard links here (e.g. some network file systems): copy the bytes.
  std::ifstream in(src, std::ios::binary);
  if (!in) throw Error(src + ": cannot open to copy to " + dst);
  AtomicFile file(dst);
  char buffer[1 << 16];
  while (in) {
    in.read(buffer, sizeof buffer);
    if (in.gcount() > 0) file.write(buffer, static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) throw Error(src + ": read error while copying to " + dst);
  file.commit();
}

void rename_no_replace(const std::string& from, const std::string& to, const std::string& if_exists) {
  fault_point(FaultOp::Rename);
  const std::string hint = if_exists.empty() ? "" : " (" + if_exists + ")";
#ifdef RENAME_NOREPLACE
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_NOREPLACE) == 0) return;
  if (errno != ENOSYS && errno != EINVAL) {
    const int err = errno;
    throw Error(to + ": cannot rename " + from + " to it: " + std::strerror(err) + (err == EEXIST ? hint : ""));
  }
#endif
  std::error_code ec;
  if (std::filesystem::exists(to, ec)) throw Error(to + ": exists already" + hint);
  if (::rename(from.c_str(), to.c_str()) != 0) {
    const int err = errno;
    throw Error(to + ": cannot rename " + from + " to it: " + std::strerror(err));
  }
}

}  // namespace liftkit::core
