// Private to data/ (include only from its .cpp files): RAII handles for the HDF5 C API,
// and the read/write helpers shared by the liftkit-pose reader, writer and the
// predictions writer. Every failure becomes a liftkit::Error naming the file, the HDF5
// path and what was expected. Header-only so that no CMake change is needed.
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

// --- reading: accepts whatever converts (h5py's float64/int64, vlen or fixed strings) ---

inline bool has_attribute(hid_t obj, const char* name) { return H5Aexists(obj, name) > 0; }
inline bool has_link(hid_t loc, const std::string& name) {
  return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0;
}

// `at` is the parent; `expected` says what the group should hold, for the message.
inline Group open_group(hid_t loc, const std::string& name, const Where& at,
                        const std::string& expected = "") {
  Where here = at.child(name);
  std::string hint = expected.empty() ? "" : "; expected " + expected;
  if (!has_link(loc, name)) fail(here, "missing group" + hint);
  {
    Object obj(H5Oopen(loc, name.c_str(), H5P_DEFAULT));
    if (!obj.valid() || H5Iget_type(obj.get()) != H5I_GROUP)
      fail(here, "is not a group" + hint, true);
  }
  Group g(H5Gopen2(loc, name.c_str(), H5P_DEFAULT));
  if (!g.valid()) fail(here, "cannot open group", true);
  return g;
}

// Names of the links in `group`, sorted by name (HDF5's name index).
inline std::vector<std::string> child_names(hid_t group, const Where& at) {
  H5G_info_t info;
  if (H5Gget_info(group, &info) < 0) fail(at, "cannot list group", true);
  std::vector<std::string> names;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    ssize_t len =
        H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (len < 0) fail(at, "cannot list group", true);
    std::string name(static_cast<size_t>(len) + 1, '\0');
    H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(),
                       H5P_DEFAULT);
    name.resize(static_cast<size_t>(len));
    names.push_back(std::move(name));
  }
  return names;
}

inline Attribute open_attribute(hid_t obj, const char* name, const Where& at,
                                const std::string& expected) {
  if (!has_attribute(obj, name)) fail(at, "missing " + attr_label(name) + "; expected " + expected);
  Attribute attr(H5Aopen(obj, name, H5P_DEFAULT));
  if (!attr.valid()) fail(at, "cannot open " + attr_label(name), true);
  return attr;
}

inline int64_t element_count(hid_t attr) {
  Space space(H5Aget_space(attr));
  return static_cast<int64_t>(H5Sget_simple_extent_npoints(space.get()));
}

// Strings, scalar or 1-D, variable-length (h5py's str) or fixed-length (numpy bytes).
inline std::vector<std::string> read_strings(hid_t obj, const char* name, const Where& at,
                                             const std::string& expected = "strings") {
  Attribute attr = open_attribute(obj, name, at, expected);
  Type file_type(H5Aget_type(attr.get()));
  H5T_class_t cls = H5Tget_class(file_type.get());
  if (cls != H5T_STRING)
    fail(at,
         attr_label(name) + ": expected " + expected + ", found " + class_name(cls) + " values");
  Space space(H5Aget_space(attr.get()));
  const int64_t n = static_cast<int64_t>(H5Sget_simple_extent_npoints(space.get()));
  std::vector<std::string> out;
  if (n <= 0) return out;
  Type mem(H5Tcopy(H5T_C_S1));
  H5Tset_cset(mem.get(), H5Tget_cset(file_type.get()));
  if (H5Tis_variable_str(file_type.get()) > 0) {
    H5Tset_size(mem.get(), H5T_VARIABLE);
    std::vector<char*> ptrs(static_cast<size_t>(n), nullptr);
    if (H5Aread(attr.get(), mem.get(), ptrs.data()) < 0)
      fail(at, "cannot read " + attr_label(name), true);
    for (char* p : ptrs) out.emplace_back(p ? p : "");
#if H5_VERSION_GE(1, 12, 0)
    H5Treclaim(mem.get(), space.get(), H5P_DEFAULT, ptrs.data());
#else
    H5Dvlen_reclaim(mem.get(), space.get(), H5P_DEFAULT, ptrs.data());
#endif
  } else {
    // Fixed length: HDF5 converts any padding (null-terminated, null- or space-padded)
    // to null padding, so each string ends at its first NUL or at `size`.
    const size_t size = H5Tget_size(file_type.get());
    H5Tset_size(mem.get(), size);
    H5Tset_strpad(mem.get(), H5T_STR_NULLPAD);
    std::vector<char> buf(size * static_cast<size_t>(n));
    if (H5Aread(attr.get(), mem.get(), buf.data()) < 0)
      fail(at, "cannot read " + attr_label(name), true);
    for (int64_t i = 0; i < n; ++i) {
      const char* s = buf.data() + static_cast<size_t>(i) * size;
      out.emplace_back(s, strnlen(s, size));
    }
  }
  return out;
}

inline std::string read_string(hid_t obj, const char* name, const Where& at) {
  std::vector<std::string> v = read_strings(obj, name, at, "a string");
  if (v.size() != 1)
    fail(at, attr_label(name) + ": expected one string, found " + std::to_string(v.size()));
  return v[0];
}

// Numbers of any integer (and, when `allow_float`, floating-point) type, any shape,
// converted by HDF5 to `mem_type`.
template <typename T>
std::vector<T> read_numbers(hid_t obj, const char* name, const Where& at, hid_t mem_type,
                            bool allow_float, const std::string& expected) {
  Attribute attr = open_attribute(obj, name, at, expected);
  Type file_type(H5Aget_type(attr.get()));
  H5T_class_t cls = H5Tget_class(file_type.get());
  if (cls != H5T_INTEGER && !(allow_float && cls == H5T_FLOAT))
    fail(at,
         attr_label(name) + ": expected " + expected + ", found " + class_name(cls) + " values");
  std::vector<T> out(static_cast<size_t>(std::max<int64_t>(0, element_count(attr.get()))));
  if (!out.empty() && H5Aread(attr.get(), mem_type, out.data()) < 0)
    fail(at, "cannot read " + attr_label(name) + " as " + expected, true);
  return out;
}

inline std::vector<int> read_ints(hid_t obj, const char* name, const Where& at,
                                  const std::string& expected = "integers") {
  std::vector<long long> wide =
      read_numbers<long long>(obj, name, at, H5T_NATIVE_LLONG, false, expected);
  std::vector<int> out;
  for (long long v : wide) {
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
      fail(at, attr_label(name) + ": value " + std::to_string(v) + " does not fit in int32");
    out.push_back(static_cast<int>(v));
  }
  return out;
}

// A scalar or a 1-element array (h5py writes either, depending on the Python value).
inline int read_int(hid_t obj, const char* name, const Where& at) {
  std::vector<int> v = read_ints(obj, name, at, "an integer");
  if (v.size() != 1)
    fail(at, attr_label(name) + ": expected one integer, found " + std::to_string(v.size()));
  return v[0];
}

inline double read_double(hid_t obj, const char* name, const Where& at) {
  std::vector<double> v = read_numbers<double>(obj, name, at, H5T_NATIVE_DOUBLE, true, "a number");
  if (v.size() != 1)
    fail(at, attr_label(name) + ": expected one number, found " + std::to_string(v.size()));
  return v[0];
}

inline std::vector<float> read_floats(hid_t obj, const char* name, const Where& at,
                                      size_t expected_count) {
  const std::string expected = std::to_string(expected_count) + " numbers";
  std::vector<float> v = read_numbers<float>(obj, name, at, H5T_NATIVE_FLOAT, true, expected);
  if (v.size() != expected_count)
    fail(at, attr_label(name) + ": expected " + expected + ", found " + std::to_string(v.size()));
  return v;
}

// Names of the registered third-party filters h5py and friends write most often.
inline std::string filter_label(H5Z_filter_t id, const char* stored_name) {
  switch (id) {
    case H5Z_FILTER_DEFLATE:
      return "gzip";
    case H5Z_FILTER_SZIP:
      return "SZIP";
    case 32000:
      return "LZF";
    case 32001:
      return "Blosc";
    case 32004:
      return "LZ4";
    case 32008:
      return "bitshuffle";
    case 32015:
      return "Zstandard";
    default:
      return stored_name != nullptr && stored_name[0] != '\0' ? stored_name : "unnamed";
  }
}

// Throws when the dataset needs a filter (a compressor) this HDF5 cannot apply, naming it:
// HDF5's own message only says that its plugin directory could not be opened. Returns
// whether any filter is used (the stored bytes may then be far fewer than the values).
inline bool check_filters(hid_t ds, const Where& at) {
  PropList dcpl(H5Dget_create_plist(ds));
  if (!dcpl.valid()) return false;
  const int n = H5Pget_nfilters(dcpl.get());
  for (int i = 0; i < n; ++i) {
    unsigned flags = 0, config = 0;
    size_t n_values = 0;
    char name[256] = {0};
    const H5Z_filter_t id =
        H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &n_values, nullptr,
                       sizeof name, name, &config);
    if (id < 0) fail(at, "cannot read the dataset's filter pipeline", true);
    if (H5Zfilter_avail(id) <= 0)
      fail(at, "dataset uses filter " + filter_label(id, name) + " (id " + std::to_string(id) +
                   "), which this HDF5 cannot decode; re-save it with gzip or no compression");
  }
  return n > 0;
}

// Refuses a claimed shape that cannot be real before anything is allocated: more values
// than int64 holds, more than kMaxDatasetValues, or (the file being smaller than the data)
// more bytes than the file stores for it: all of them uncompressed, at most
// kMaxCompressionRatio times as many through a filter (gzip's limit is about 1032:1).
inline constexpr int64_t kMaxDatasetValues = int64_t{1} << 31;  // 8 GiB of float32
inline constexpr int64_t kMaxCompressionRatio = 1032;
inline void check_claimed_size(hid_t ds, const std::vector<hsize_t>& dims, size_t value_bytes,
                               bool filtered, const Where& at) {
  std::string shape = "[";
  for (size_t i = 0; i < dims.size(); ++i) shape += (i ? ", " : "") + std::to_string(dims[i]);
  shape += "]";
  // The product, stopping before it could overflow: `too_many` means it passed the limit.
  const bool empty = std::find(dims.begin(), dims.end(), hsize_t{0}) != dims.end();
  hsize_t values = empty ? 0 : 1;
  bool too_many = false;
  for (size_t i = 0; !empty && !too_many && i < dims.size(); ++i) {
    too_many = values > static_cast<hsize_t>(kMaxDatasetValues) / dims[i];
    values *= dims[i];
  }
  if (too_many || values > static_cast<hsize_t>(kMaxDatasetValues))
    fail(at, "shape " + shape + " claims " +
                 (too_many ? "more than " + std::to_string(kMaxDatasetValues)
                           : std::to_string(values)) +
                 " values; the limit is " + std::to_string(kMaxDatasetValues) +
                 " values per dataset");
  const hsize_t stored = H5Dget_storage_size(ds);
  const hsize_t needed = values * std::max<size_t>(value_bytes, 1);
  const hsize_t limit = filtered ? stored * kMaxCompressionRatio : stored;
  if (needed > limit)
    fail(at, "shape " + shape + " claims " + std::to_string(values) + " values (" +
                 std::to_string(needed) + " bytes) but the file stores " + std::to_string(stored) +
                 " bytes for it" +
                 (filtered ? " compressed (at most " + std::to_string(kMaxCompressionRatio) +
                                 " times as much uncompressed)"
                           : "") +
                 "; expected a dataset whose values are all written");
}

// A whole floating-point dataset (float32 or float64, any rank), converted to float32.
// `at` is the parent group.
inline FloatArray read_float_dataset(hid_t loc, const std::string& name, const Where& at) {
  const Where here = at.child(name);
  DataSet ds(H5Dopen2(loc, name.c_str(), H5P_DEFAULT));
  if (!ds.valid()) fail(here, "is not a readable dataset", true);
  Type file_type(H5Dget_type(ds.get()));
  H5T_class_t cls = H5Tget_class(file_type.get());
  if (cls != H5T_FLOAT)
    fail(here, "expected a floating-point dataset, found " + class_name(cls) + " values");
  Space space(H5Dget_space(ds.get()));
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) fail(here, "cannot read the dataset's shape", true);
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  const bool filtered = check_filters(ds.get(), here);
  check_claimed_size(ds.get(), dims, H5Tget_size(file_type.get()), filtered, here);
  FloatArray out(std::vector<int64_t>(dims.begin(), dims.end()));
  if (out.numel() > 0 &&
      H5Dread(ds.get(), H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail(here, "cannot read dataset", true);
  return out;
}

// --- writing: strings as variable-length UTF-8, ints as int32, floats as float32/64 ---

// `at` is the parent.
inline Group create_group(hid_t loc, const std::string& name, const Where& at) {
  Group g(H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
  if (!g.valid()) fail(at.child(name), "cannot create group", true);
  return g;
}

inline Space make_space(size_t n, bool scalar) {
  if (scalar) return Space(H5Screate(H5S_SCALAR));
  hsize_t dim = n;
  return Space(H5Screate_simple(1, &dim, nullptr));
}

inline void write_attribute(hid_t obj, const char* name, hid_t file_type, hid_t mem_type,
                            const void* data, size_t n, bool scalar, const Where& at) {
  Space space = make_space(n, scalar);
  Attribute attr(H5Acreate2(obj, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT));
  // An empty array (a skeleton without left/right pairs) has nothing to write, and
  // H5Awrite rejects the null buffer an empty vector may give.
  const bool empty = !scalar && n == 0;
  if (!space.valid() || !attr.valid() || (!empty && H5Awrite(attr.get(), mem_type, data) < 0))
    fail(at, "cannot write " + attr_label(name), true);
}

inline Type utf8_string_type() {
  Type t(H5Tcopy(H5T_C_S1));
  H5Tset_size(t.get(), H5T_VARIABLE);
  H5Tset_cset(t.get(), H5T_CSET_UTF8);
  return t;
}

inline void write_strings(hid_t obj, const char* name, const std::vector<std::string>& values,
                          const Where& at) {
  std::vector<const char*> ptrs;
  for (const std::string& s : values) ptrs.push_back(s.c_str());
  Type t = utf8_string_type();
  write_attribute(obj, name, t.get(), t.get(), ptrs.data(), ptrs.size(), false, at);
}

inline void write_string(hid_t obj, const char* name, const std::string& value, const Where& at) {
  const char* p = value.c_str();
  Type t = utf8_string_type();
  write_attribute(obj, name, t.get(), t.get(), &p, 1, true, at);
}

inline void write_int(hid_t obj, const char* name, int value, const Where& at) {
  write_attribute(obj, name, H5T_STD_I32LE, H5T_NATIVE_INT, &value, 1, true, at);
}

inline void write_ints(hid_t obj, const char* name, const std::vector<int>& values,
                       const Where& at) {
  write_attribute(obj, name, H5T_STD_I32LE, H5T_NATIVE_INT, values.data(), values.size(), false,
                  at);
}

inline void write_double(hid_t obj, const char* name, double value, const Where& at) {
  write_attribute(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value, 1, true, at);
}

template <size_t N>
void write_floats(hid_t obj, const char* name, const std::array<float, N>& values,
                  const Where& at) {
  write_attribute(obj, name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, values.data(), N, false, at);
}

// Writes `array` as a float32 dataset, keeping only the first `keep` entries of axis
// `frame_axis`: trimming without a copy, through a hyperslab of the in-memory array.
//
// Contiguous and uncompressed: float pose coordinates compress poorly and every training
// run reads the whole file. Measured on a 283 MB synthetic H36M-sized file (docs/data-
// format.md): gzip 1 saved 10% but made reads ~8x slower, shuffle + gzip 1 saved 27% at ~3x.
inline void write_float_dataset(hid_t loc, const std::string& name, const FloatArray& array,
                                int frame_axis, int64_t keep, const Where& at) {
  const Where here = at.child(name);
  LIFTKIT_ASSERT(array.numel() == static_cast<int64_t>(array.values.size()), here.path);
  LIFTKIT_ASSERT(frame_axis < array.rank() && keep <= array.dim(frame_axis), here.path);
  std::vector<hsize_t> mem_dims(array.shape.begin(), array.shape.end());
  std::vector<hsize_t> file_dims = mem_dims;
  file_dims[static_cast<size_t>(frame_axis)] = static_cast<hsize_t>(keep);
  const int rank = static_cast<int>(mem_dims.size());
  Space mem(H5Screate_simple(rank, mem_dims.data(), nullptr));
  Space file(H5Screate_simple(rank, file_dims.data(), nullptr));
  std::vector<hsize_t> start(mem_dims.size(), 0);
  if (!mem.valid() || !file.valid() ||
      H5Sselect_hyperslab(mem.get(), H5S_SELECT_SET, start.data(), nullptr, file_dims.data(),
                          nullptr) < 0)
    fail(here, "cannot describe dataset shape " + shape_string(array.shape), true);
  DataSet ds(H5Dcreate2(loc, name.c_str(), H5T_IEEE_F32LE, file.get(), H5P_DEFAULT, H5P_DEFAULT,
                        H5P_DEFAULT));
  if (!ds.valid() ||
      H5Dwrite(ds.get(), H5T_NATIVE_FLOAT, mem.get(), file.get(), H5P_DEFAULT, array.data()) < 0)
    fail(here, "cannot write dataset", true);
}

// Root attributes and /skeleton, shared by dataset and predictions files.
inline void write_header(hid_t file, const std::string& format, int version,
                         const std::string& layout, double fps, const Skeleton& skeleton,
                         const Where& root) {
  write_string(file, "format", format, root);
  write_int(file, "version", version, root);
  write_string(file, "layout", layout, root);
  write_double(file, "fps", fps, root);
  Group sk = create_group(file, "skeleton", root);
  const Where at = root.child("skeleton");
  write_strings(sk.get(), "joint_names", skeleton.joint_names, at);
  write_ints(sk.get(), "parents", skeleton.parents, at);
  write_ints(sk.get(), "joints_left", skeleton.joints_left, at);
  write_ints(sk.get(), "joints_right", skeleton.joints_right, at);
}

// Builds the file in memory (HDF5's core driver, no backing store), then writes its image
// through AtomicFile ("<path>.tmp-<pid>", fsync, rename over `path`, which POSIX makes
// atomic). HDF5 itself never writes to disk: in HDF5 1.10 a metadata flush that fails (a
// full disk) leaves the file impossible to close, and the library's exit-time clean-up
// then crashes. On any failure nothing is left behind, an existing file at `path` is
// untouched, and the error propagates. Peak memory: the caller's data plus about twice
// the file's size, while the image is copied out.
inline void write_atomically(const std::string& path, const std::function<void(hid_t file)>& body) {
  QuietErrors quiet;
  const Where file_at{path, ""};
  PropList fapl(H5Pcreate(H5P_FILE_ACCESS));
  constexpr size_t kGrowBytes = size_t{16} << 20;  // the in-memory image grows 16 MiB at a time
  if (!fapl.valid() || H5Pset_fapl_core(fapl.get(), kGrowBytes, /*backing_store=*/0) < 0)
    fail(file_at, "cannot set up an in-memory HDF5 file", true);
  File file(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()));
  if (!file.valid()) fail(file_at, "cannot create an in-memory HDF5 file", true);
  body(file.get());
  if (H5Fflush(file.get(), H5F_SCOPE_GLOBAL) < 0) fail(file_at, "cannot flush the in-memory HDF5 file", true);
  const ssize_t size = H5Fget_file_image(file.get(), nullptr, 0);
  if (size < 0) fail(file_at, "cannot build the HDF5 file image", true);
  std::vector<char> image(static_cast<size_t>(size));
  if (H5Fget_file_image(file.get(), image.data(), image.size()) != size)
    fail(file_at, "cannot build the HDF5 file image", true);
  if (!file.close()) fail(file_at, "cannot close the in-memory HDF5 file", true);
  core::AtomicFile out(path);  // throws naming the temp file when it cannot be created
  out.write(image.data(), image.size());
  out.commit();  // throws with the first write error (e.g. "No space left on device")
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
