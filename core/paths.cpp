#include "core/paths.h"

#include <sys/stat.h>

#include <optional>
#include <utility>

#include "core/error.h"

namespace liftkit::core {
namespace fs = std::filesystem;

std::string describe_file_type(const fs::file_status& st) {
  switch (st.type()) {
    case fs::file_type::directory:
      return "a directory";
    case fs::file_type::fifo:
      return "a named pipe (FIFO)";
    case fs::file_type::socket:
      return "a socket";
    case fs::file_type::character:
      return "a character device";
    case fs::file_type::block:
      return "a block device";
    case fs::file_type::regular:
      return "a regular file";
    default:
      return "not a regular file";
  }
}

void require_regular_file(const std::string& path, const std::string& expected) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (!fs::exists(st)) throw Error(path + ": no such file; expected " + expected);
  if (!fs::is_regular_file(st))
    throw Error(path + ": is " + describe_file_type(st) + ", not a regular file; expected " + expected);
}

std::optional<std::string> missing_parent_directory(const std::string& path) {
  const fs::path parent = fs::path(path).parent_path();
  std::error_code ec;
  if (parent.empty() || fs::is_directory(parent, ec)) return std::nullopt;
  return parent.string();
}

namespace {

struct Identity {
  dev_t dev;
  ino_t ino;
  bool operator==(const Identity& o) const { return dev == o.dev && ino == o.ino; }
};

// The file a name denotes: with `follow`, what it points to (an input is read through its
// links); without, the directory entry itself (an atomic write replaces a link).
std::optional<Identity> identity(const std::string& path, bool follow) {
  struct stat st {};
  if ((follow ? ::stat(path.c_str(), &st) : ::lstat(path.c_str(), &st)) != 0) return std::nullopt;
  return Identity{st.st_dev, st.st_ino};
}

// The absolute, normalised name of an output, its last component unresolved (for outputs
// that do not exist yet: "./a.bvh", "d/../a.bvh" and "a.bvh" are one name).
fs::path output_name(const std::string& path) {
  std::error_code ec;
  const fs::path p = fs::absolute(path, ec).lexically_normal();
  if (!p.has_filename()) return p;
  return fs::weakly_canonical(p.parent_path(), ec) / p.filename();
}

std::string quoted(const PathUse& u) { return u.option + " '" + u.path + "'"; }

}  // namespace

void check_path_uses(const std::vector<PathUse>& uses) {
  for (const PathUse& u : uses) {
    std::error_code ec;
    if (u.path.empty()) throw UsageError(u.option + " is empty; expected a path");
    if (u.role == PathRole::InputFile) {
      const fs::file_status st = fs::status(u.path, ec);
      if (!fs::exists(st)) throw UsageError(quoted(u) + ": no such file");
      if (!fs::is_regular_file(st))
        throw UsageError(quoted(u) + " is " + describe_file_type(st) + "; expected a regular file to read");
    } else if (u.role == PathRole::OutputFile) {
      const fs::file_status st = fs::symlink_status(u.path, ec);
      if (fs::exists(st) && !fs::is_regular_file(st) && !fs::is_symlink(st))
        throw UsageError(quoted(u) + " is " + describe_file_type(st) +
                         "; expected a file to write (writing would replace it)");
      if (fs::is_symlink(st) && fs::is_directory(fs::status(u.path, ec)))
        throw UsageError(quoted(u) + " is a link to a directory; expected a file to write");
    } else {
      const fs::file_status st = fs::status(u.path, ec);
      if (fs::exists(st) && !fs::is_directory(st))
        throw UsageError(quoted(u) + " is " + describe_file_type(st) + "; expected a directory (or a new name)");
    }
  }
  for (size_t i = 0; i < uses.size(); ++i) {
    const PathUse& out = uses[i];
    if (out.role == PathRole::InputFile) continue;
    const auto out_id = identity(out.path, /*follow=*/out.role == PathRole::OutputDir);
    for (size_t k = 0; k < uses.size(); ++k) {
      const PathUse& other = uses[k];
      if (k == i) continue;
      if (other.role == PathRole::InputFile) {
        if (out_id && out_id == identity(other.path, /*follow=*/true))
          throw UsageError(quoted(out) + " is the same file as " + quoted(other) +
                           "; writing it would destroy the input: choose another path");
      } else if (k < i) {
        const auto other_id = identity(other.path, other.role == PathRole::OutputDir);
        if ((out_id && other_id && *out_id == *other_id) || output_name(out.path) == output_name(other.path))
          throw UsageError(quoted(out) + " and " + quoted(other) +
                           " name the same path; expected a different file for each output");
      }
    }
  }
}

}  // namespace liftkit::core
