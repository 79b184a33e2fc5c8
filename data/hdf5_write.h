// Private to data/: writing attributes and datasets through the HDF5 C API (strings as
// variable-length UTF-8, ints as int32, floats as float32/64), the shared file header, and
// write_atomically: the whole file built in memory, then published through AtomicFile.
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "data/array.h"
#include "core/atomic_file.h"
#include "data/dataset.h"
#include "data/hdf5_handles.h"

namespace liftkit::data::h5 {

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
