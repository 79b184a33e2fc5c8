// What a command may read and write, checked before any work: every input a regular file,
// no output an input or another output of the same command, no output a directory, device,
// FIFO or socket. One rule for every command (the CLI tags each path option with its role,
// cli/commands.h), and the readers' own first check (require_regular_file).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace liftkit::core {

// "a directory", "a named pipe (FIFO)", "a socket", "a character device", ... for a path
// that exists but is no regular file.
std::string describe_file_type(const std::filesystem::file_status& st);

// Throws liftkit::Error "PATH: no such file" or "PATH: is a named pipe (FIFO), not a regular
// file; expected WHAT" unless `path` names an existing regular file (symbolic links
// followed). Every reader checks this before opening: a FIFO with no writer blocks an open
// forever, and a device may never end.
void require_regular_file(const std::string& path, const std::string& expected);

// The directory an output file `path` would go into, when it is not an existing directory
// (for a refusal naming it before any work is done); nullopt when it exists or when `path`
// has no directory part (the current directory).
std::optional<std::string> missing_parent_directory(const std::string& path);

enum class PathRole {
  InputFile,   // read: must be an existing regular file
  OutputFile,  // written atomically (temp file, then rename over the name)
  OutputDir,   // a directory written into (created if missing)
};

struct PathUse {
  std::string option;  // as the user wrote it, e.g. "--out"
  std::string path;
  PathRole role;
};

// Throws liftkit::UsageError naming the option(s) and path(s) when:
// - an input is missing or not a regular file;
// - an output file exists as a directory, device, FIFO or socket (an output directory
//   exists as anything but a directory);
// - an output file is an input (the same file: `./` spellings, `..` and hard links count,
//   and an output that is a symbolic link to an input does not, since the atomic write
//   replaces the link, not its target);
// - two outputs name the same path.
void check_path_uses(const std::vector<PathUse>& uses);

}  // namespace liftkit::core
