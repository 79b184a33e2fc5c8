// Private to data/ (include only from its .cpp files): RAII handles for the HDF5 C API,
// error places (Where) and messages, and opening a file. The read helpers are in
// hdf5_read.h, the write helpers in hdf5_write.h. Every failure becomes a liftkit::Error
// naming the file, the HDF5 path and what was expected. Header-only (three small headers
// used by five readers and writers of data/).
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "data/array.h"
#include "core/atomic_file.h"
#include "data/dataset.h"
#include "core/error.h"
#include "core/paths.h"

namespace liftkit::data::h5 {

// One owned hid_t, closed by `Close` (H5Fclose, H5Gclose, ...). Movable, not copyable:
// the unique_ptr-with-deleter idiom for an integer handle, which unique_ptr cannot hold.
template <herr_t (*Close)(hid_t)>
class Handle {
 public:
  Handle() = default;
  explicit Handle(hid_t id) : id_(id) {}
  Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, H5I_INVALID_HID)) {}
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      close();
      id_ = std::exchange(other.id_, H5I_INVALID_HID);
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { close(); }

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  // Closes now and says whether HDF5 succeeded: closing a file flushes it, so a writer
  // checks this rather than leaving it to the destructor.
  bool close() { return !valid() || Close(std::exchange(id_, H5I_INVALID_HID)) >= 0; }

 private:
  hid_t id_ = H5I_INVALID_HID;
};

using File = Handle<H5Fclose>;
using Group = Handle<H5Gclose>;
using DataSet = Handle<H5Dclose>;
using Attribute = Handle<H5Aclose>;
using Space = Handle<H5Sclose>;
using Type = Handle<H5Tclose>;
using PropList = Handle<H5Pclose>;
using Object = Handle<H5Oclose>;

// Turns off HDF5's automatic printing of its error stack for the scope and restores the
// caller's setting afterwards: our messages say more, and a library should not print a
// 20-line trace for an error its caller may well catch.
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// Where a message points: the file and the HDF5 path ("/subjects/S1/cameras/54138969");
// an empty path for errors about the file as a whole.
struct Where {
  std::string file;
  std::string path;
  Where child(const std::string& name) const {
    return {file, path == "/" ? "/" + name : path + "/" + name};
  }
};

// The most specific entry of HDF5's error stack ("file signature not found"), or "".
// Must run before the next HDF5 call, which clears the stack.
inline std::string hdf5_error_detail() {
  std::string detail;
  auto take_first = [](unsigned n, const H5E_error2_t* err, void* out) -> herr_t {
    if (n == 0 && err->desc != nullptr) *static_cast<std::string*>(out) = err->desc;
    return 0;
  };
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, take_first, &detail);
  return detail;
}

// Throws "FILE: PATH: what" (+ " (HDF5: detail)" when asked and HDF5 has one).
[[noreturn]] inline void fail(const Where& at, const std::string& what,
                              bool with_hdf5_detail = false) {
  std::string detail = with_hdf5_detail ? hdf5_error_detail() : std::string();
  std::string msg = at.file + ": " + (at.path.empty() ? "" : at.path + ": ") + what;
  if (!detail.empty()) msg += " (HDF5: " + detail + ")";
  throw Error(msg);
}

inline std::string attr_label(const char* name) { return std::string("attribute '") + name + "'"; }

inline std::string class_name(H5T_class_t c) {
  switch (c) {
    case H5T_INTEGER:
      return "integer";
    case H5T_FLOAT:
      return "floating-point";
    case H5T_STRING:
      return "string";
    case H5T_COMPOUND:
      return "compound";
    case H5T_ENUM:
      return "enum";
    case H5T_ARRAY:
      return "array";
    default:
      return "non-numeric";
  }
}

// --- opening: refuse what is not a regular HDF5 file before HDF5 touches it ---

// Throws unless `path` names an existing regular file (symbolic links followed). Checked
// before any open: opening a FIFO with no writer blocks forever, a device may never end.
inline void require_regular_file(const std::string& path, const std::string& expected) {
  std::error_code ec;
  const std::filesystem::file_status st = std::filesystem::status(path, ec);
  if (!std::filesystem::exists(st)) fail({path, ""}, "no such file");
  if (!std::filesystem::is_regular_file(st))
    fail({path, ""}, "is " + core::describe_file_type(st) + ", not a regular file; expected " + expected);
}

// Opens an existing HDF5 file read-only; `expected` says what it should be, for messages.
inline File open_file(const std::string& path, const std::string& expected) {
  require_regular_file(path, expected);
  if (H5Fis_hdf5(path.c_str()) <= 0) fail({path, ""}, "not an HDF5 file; expected " + expected);
  File file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT));
  if (!file.valid()) fail({path, ""}, "cannot open the HDF5 file", true);
  return file;
}

}  // namespace liftkit::data::h5

namespace liftkit::data::detail {

// validate()'s checks on a const dataset (defined in validate.cpp): throws on the first
// problem and prints the trimming warning, but changes nothing. Values are checked only
// in the frames that are kept (kept_frames), so the writer can trim while writing.
void check_dataset(const Dataset& dataset, const std::string& source);
// J >= 1, one name per joint, parents form one tree, left/right pairs in range.
void check_skeleton(const Skeleton& skeleton, const std::string& source);
// A name HDF5 stores as one link: non-empty, no '/', not "." (`what`: "subject", ...).
void check_name(const std::string& name, const std::string& what, const h5::Where& at);
// Frames kept after trimming: the shorter of the 2D and 3D lengths (2D's without 3D).
int64_t kept_frames(const Action& action);

}  // namespace liftkit::data::detail
