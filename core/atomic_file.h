// Crash-safe publishing, once for every writer: data goes to "<path>.tmp-<pid>" and is
// renamed over `path` only once it is complete and flushed, so readers see the old file or
// the new one, never half; copies by hard link; directories renamed without replacing.
#pragma once

#include <cstddef>
#include <ostream>
#include <string>

namespace liftkit::core {

class AtomicFile {
 public:
  // Creates the temporary file next to `path`; throws liftkit::Error naming both on failure.
  explicit AtomicFile(std::string path);
  ~AtomicFile();  // removes the temporary file unless commit() succeeded
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  // Appends bytes; on failure returns false and remembers the error (no exception, so it
  // can back a writer callback inside LibTorch). Later writes are ignored after a failure.
  bool write(const void* data, size_t bytes);
  // Flushes to disk and renames over `path`; throws liftkit::Error (with the first write
  // error, if any) and removes the temporary file on failure.
  void commit();

  bool failed() const { return !error_.empty(); }
  const std::string& temp_path() const { return temp_path_; }

 private:
  std::string path_, temp_path_;
  int fd_ = -1;
  std::string error_;  // first failure, e.g. "No space left on device"
  bool committed_ = false;
};

// The temporary file every liftkit writer fills before renaming it over `path`:
// "<path>.tmp-<pid>", in the same directory so the rename stays on one file system.
std::string temp_path_beside(const std::string& path);

// Removes what a killed writer leaves: "<name>.tmp-<pid>" files and directories in `dir`
// (every name, or only `name`'s temporaries when given) whose process is no longer
// running, one line each on `out`. Temporaries of live processes are kept. Every writer
// applies it before it writes: the trainer to its run directory, the experiment runner to
// its directory, `export triton` to the model's directory, and the CLI to the directory of
// each output file.
void remove_stale_temp_files(const std::string& dir, std::ostream& out, const std::string& name = "");

// Writes `text` to `path` through an AtomicFile.
void write_text_atomically(const std::string& path, const std::string& text);

// Makes `dst` a copy of the finished file `src`, atomically: a hard link when the file
// system allows (free; later renames over `src` do not affect it), else a byte copy
// through an AtomicFile. Throws liftkit::Error naming dst on failure.
void publish_copy(const std::string& src, const std::string& dst);

// Publishes a finished file or directory `from` as `to` with one rename that refuses to
// replace an existing `to` (renameat2 RENAME_NOREPLACE; where the kernel lacks it, a check
// then rename(2)). Throws liftkit::Error naming `to`; when `to` exists, with `if_exists`
// (e.g. "another export wrote this version meanwhile; run again") after the reason.
void rename_no_replace(const std::string& from, const std::string& to, const std::string& if_exists);

// fsync(2) of a directory, making renames into it durable; a failure here loses nothing,
// so it is not reported.
void sync_directory(const std::string& dir);

}  // namespace liftkit::core
