// Private to data/: typed reads of attributes and datasets through the HDF5 C API,
// accepting whatever converts (h5py's float64/int64, variable-length or fixed strings),
// with size and filter checks before any allocation. Errors name the file and HDF5 path.
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "data/array.h"
#include "data/hdf5_handles.h"

namespace liftkit::data::h5 {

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

}  // namespace liftkit::data::h5
