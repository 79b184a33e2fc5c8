// Structure-aware fuzzing of the liftkit-pose reader (data/dataset.h read_dataset, which
// validates). The input bytes are decoded (FuzzedDataProvider) into an HDF5 file built with
// HDF5's own writer: a liftkit-pose layout whose every attribute and dataset may be missing,
// of another type (strings, int8..int64, float32/64, compound), another shape (scalar, 0..3-D,
// empty), oddly named or valued (NaN, inf, huge, negative), and whose datasets may be chunked,
// gzip-compressed or claim far more values than they store. libhdf5 itself never sees
// corrupt bytes here, so what breaks is liftkit's. Accepted datasets must write back
// (write_dataset) and read back.
#include <fuzzer/FuzzedDataProvider.h>
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "data/dataset.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

namespace {

class Builder {
 public:
  explicit Builder(FuzzedDataProvider& p) : p_(p) {}

  // True about once in `n` draws; false once the input is used up, so that an empty input
  // builds a valid file and the fuzzer mutates away from one.
  bool rare(int n) { return p_.ConsumeIntegralInRange<int>(0, n - 1) == n - 1; }

  // A name: mostly the expected one, sometimes fuzzed bytes.
  std::string name(const char* usual) {
    if (!rare(16)) return usual;
    return p_.ConsumeRandomLengthString(12);
  }

  // Numbers mostly plausible, sometimes extreme.
  double number(double lo, double hi) {
    switch (p_.ConsumeIntegralInRange<int>(0, 15)) {
      case 15: return std::numeric_limits<double>::quiet_NaN();
      case 14: return std::numeric_limits<double>::infinity();
      case 13: return -1e300;
      case 12: return p_.ConsumeFloatingPoint<double>();
      case 11: return std::numeric_limits<double>::max();
      default: return p_.ConsumeFloatingPointInRange<double>(lo, hi);
    }
  }

  // One attribute: `kind` is what liftkit expects ('s' string(s), 'i' integer(s), 'f'
  // number(s)), `count` its usual length (0: scalar). Often as expected, sometimes another
  // type or length, sometimes missing.
  void attribute(hid_t obj, const char* usual_name, char kind, size_t count,
                 const std::vector<double>& usual_values = {}, const std::vector<std::string>& usual_strings = {}) {
    if (rare(32)) return;  // missing
    const std::string n = name(usual_name);
    if (rare(8)) kind = "sifc"[p_.ConsumeIntegralInRange<int>(0, 3)];
    bool scalar = count == 0;
    size_t len = count == 0 ? 1 : count;
    if (rare(8)) {
      scalar = p_.ConsumeBool();
      len = scalar ? 1 : p_.ConsumeIntegralInRange<size_t>(0, 40);
    }
    hsize_t dims[2] = {len, 1};
    const int rank = scalar ? 0 : (rare(16) ? 2 : 1);
    hid_t space = scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims, nullptr);
    if (kind == 's') {
      const bool variable = !p_.ConsumeBool();
      std::vector<std::string> strings;
      for (size_t i = 0; i < len; ++i)
        strings.push_back(i < usual_strings.size() && !rare(8)
                              ? usual_strings[i]
                              : p_.ConsumeRandomLengthString(16));
      hid_t type = H5Tcopy(H5T_C_S1);
      if (p_.ConsumeBool()) H5Tset_cset(type, H5T_CSET_UTF8);
      if (variable) {
        H5Tset_size(type, H5T_VARIABLE);
        std::vector<const char*> ptrs;
        for (const auto& s : strings) ptrs.push_back(s.c_str());
        hid_t a = H5Acreate2(obj, n.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0 && !ptrs.empty()) H5Awrite(a, type, ptrs.data());
        if (a >= 0) H5Aclose(a);
      } else {
        const size_t width = 24 - p_.ConsumeIntegralInRange<size_t>(0, 23);
        H5Tset_size(type, width);
        H5Tset_strpad(type, p_.ConsumeBool() ? H5T_STR_NULLPAD : (p_.ConsumeBool() ? H5T_STR_NULLTERM : H5T_STR_SPACEPAD));
        std::vector<char> buf(width * len, '\0');
        for (size_t i = 0; i < len; ++i) strings[i].copy(buf.data() + i * width, width);
        hid_t a = H5Acreate2(obj, n.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0 && !buf.empty()) H5Awrite(a, type, buf.data());
        if (a >= 0) H5Aclose(a);
      }
      H5Tclose(type);
    } else if (kind == 'c') {
      hid_t type = H5Tcreate(H5T_COMPOUND, 8);
      H5Tinsert(type, "a", 0, H5T_NATIVE_INT);
      H5Tinsert(type, "b", 4, H5T_NATIVE_FLOAT);
      std::vector<char> buf(8 * len, 0);
      hid_t a = H5Acreate2(obj, n.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
      if (a >= 0) {
        if (!buf.empty()) H5Awrite(a, type, buf.data());
        H5Aclose(a);
      }
      H5Tclose(type);
    } else {
      std::vector<double> values;
      for (size_t i = 0; i < len; ++i)
        values.push_back(i < usual_values.size() && !rare(8)
                             ? usual_values[i]
                             : number(-1e4, 1e4));
      hid_t file_type = kind == 'i' ? int_type() : float_type();
      hid_t a = H5Acreate2(obj, n.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT);
      if (a >= 0) {
        // int values are converted by HDF5 (clipped when out of range), never by C++ casts.
        if (!values.empty()) H5Awrite(a, H5T_NATIVE_DOUBLE, values.data());
        H5Aclose(a);
      }
    }
    H5Sclose(space);
  }

  // A float dataset: usually [dims...] as given (negative = fuzzed length), sometimes another
  // rank, type or storage.
  void dataset(hid_t loc, const char* usual_name, std::vector<int64_t> usual_dims, double lo, double hi) {
    if (rare(32)) return;
    const std::string n = name(usual_name);
    std::vector<hsize_t> dims;
    for (int64_t d : usual_dims) dims.push_back(d >= 0 && !rare(16)
                                                     ? static_cast<hsize_t>(d)
                                                     : p_.ConsumeIntegralInRange<hsize_t>(0, 6));
    if (rare(16)) {
      dims.resize(p_.ConsumeIntegralInRange<size_t>(0, 5));
      for (auto& d : dims) d = p_.ConsumeIntegralInRange<hsize_t>(0, 5);
    }
    // Claims more values than are written: huge dimensions with unwritten chunks.
    const bool huge = rare(32);
    if (huge && !dims.empty()) dims[p_.ConsumeIntegralInRange<size_t>(0, dims.size() - 1)] = p_.ConsumeIntegralInRange<hsize_t>(1, hsize_t{1} << 40);
    hsize_t total = 1;
    bool overflow = false;
    for (hsize_t d : dims) {
      if (d != 0 && total > (hsize_t{1} << 50) / d) overflow = true;
      total *= d;
    }
    if (overflow) return;
    const bool chunked = huge || rare(8);
    const bool gzip = chunked && p_.ConsumeBool();
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    if (chunked && !dims.empty()) {
      std::vector<hsize_t> chunk(dims.size());
      for (size_t i = 0; i < dims.size(); ++i) chunk[i] = std::max<hsize_t>(1, std::min<hsize_t>(dims[i], 4));
      H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data());
      if (gzip) H5Pset_deflate(dcpl, 1);
    }
    hid_t type = rare(16) ? int_type() : float_type();
    hid_t space = dims.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    hid_t ds = H5Dcreate2(loc, n.c_str(), type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    if (ds >= 0) {
      if (!huge && total <= 4096) {
        std::vector<double> values(dims.empty() ? 1 : total);
        const bool constant = p_.ConsumeBool();
        const double c = number(lo, hi);
        for (auto& v : values) v = constant ? c : (p_.remaining_bytes() > 0 ? number(lo, hi) : c);
        if (!values.empty()) H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
      }
      H5Dclose(ds);
    }
    H5Sclose(space);
    H5Pclose(dcpl);
  }

  hid_t group(hid_t loc, const std::string& n) {
    return H5Gcreate2(loc, n.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  }

  FuzzedDataProvider& p_;

 private:
  hid_t int_type() {
    const hid_t types[] = {H5T_STD_I32LE, H5T_STD_I64LE, H5T_STD_I8LE, H5T_STD_U8LE, H5T_STD_U64BE, H5T_STD_I16BE};
    return types[p_.ConsumeIntegralInRange<int>(0, 5)];
  }
  hid_t float_type() {
    const hid_t types[] = {H5T_IEEE_F32LE, H5T_IEEE_F64LE, H5T_IEEE_F32BE, H5T_IEEE_F64BE};
    return types[p_.ConsumeIntegralInRange<int>(0, 3)];
  }
};

const std::vector<std::string> kJointNames{"Hip", "RHip", "RKnee", "RFoot", "LHip", "LKnee", "LFoot", "Spine", "Thorax",
                                           "Neck", "Head", "LShoulder", "LElbow", "LWrist", "RShoulder", "RElbow", "RWrist"};
const std::vector<double> kParents{-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15};

void build(FuzzedDataProvider& p, hid_t file) {
  Builder b(p);
  b.attribute(file, "format", 's', 0, {}, {"liftkit-pose"});
  b.attribute(file, "version", 'i', 0, {1});
  b.attribute(file, "layout", 's', 0, {}, {"h36m17"});
  b.attribute(file, "fps", 'f', 0, {50});
  // A small skeleton: the first J joints of Human3.6M's (parents then still form a tree).
  const int J = 17 - p.ConsumeIntegralInRange<int>(0, 16);
  const size_t pairs = p.ConsumeIntegralInRange<size_t>(0, 3);
  if (!b.rare(32)) {
    hid_t sk = b.group(file, b.name("skeleton"));
    if (sk >= 0) {
      b.attribute(sk, "joint_names", 's', J, {}, kJointNames);
      b.attribute(sk, "parents", 'i', J, kParents);
      b.attribute(sk, "joints_left", 'i', pairs, {4, 5, 6});
      b.attribute(sk, "joints_right", 'i', pairs, {1, 2, 3});
      H5Gclose(sk);
    }
  }
  if (b.rare(32)) return;
  hid_t subjects = b.group(file, b.name("subjects"));
  if (subjects < 0) return;
  const int n_subjects = 2 - p.ConsumeIntegralInRange<int>(-1, 2);  // 0..3, 2 when exhausted
  for (int s = 0; s < n_subjects; ++s) {
    hid_t subject = b.group(subjects, b.name(s == 0 ? "S1" : s == 1 ? "S5" : "S9"));
    if (subject < 0) continue;
    const int n_cameras = 1 - p.ConsumeIntegralInRange<int>(-1, 1);
    std::vector<std::string> ids;
    if (!b.rare(32)) {
      hid_t cams = b.group(subject, b.name("cameras"));
      for (int c = 0; cams >= 0 && c < n_cameras; ++c) {
        const std::string id = b.name(c == 0 ? "54138969" : "55011271");
        hid_t cam = b.group(cams, id);
        if (cam < 0) continue;
        ids.push_back(id);
        b.attribute(cam, "res_w", 'i', 0, {1000});
        b.attribute(cam, "res_h", 'i', 0, {1002});
        b.attribute(cam, "focal_length", 'f', 2, {1145, 1144});
        b.attribute(cam, "center", 'f', 2, {512, 515});
        b.attribute(cam, "radial_distortion", 'f', 3, {-0.2, 0.2, -0.001});
        b.attribute(cam, "tangential_distortion", 'f', 2, {-0.0009, -0.002});
        b.attribute(cam, "orientation", 'f', 4, {0.14, -0.79, 0.58, -0.12});
        b.attribute(cam, "translation", 'f', 3, {1.84, 4.95, 1.56});
        H5Gclose(cam);
      }
      if (cams >= 0) H5Gclose(cams);
    }
    hid_t actions = b.group(subject, b.name("actions"));
    const int n_actions = 1 - p.ConsumeIntegralInRange<int>(-1, 1);
    for (int a = 0; actions >= 0 && a < n_actions; ++a) {
      hid_t action = b.group(actions, b.name(a == 0 ? "Walking 1" : "Sitting"));
      if (action < 0) continue;
      const int64_t C = static_cast<int64_t>(ids.size()), T = 12 - p.ConsumeIntegralInRange<int64_t>(0, 12);
      const int64_t T3 = b.rare(4) ? p.ConsumeIntegralInRange<int64_t>(0, 20) : T;
      b.attribute(action, "cameras", 's', ids.size(), {}, ids);
      b.dataset(action, "keypoints_2d", {C, T, J, 2}, 0, 1000);
      if (!p.ConsumeBool()) b.dataset(action, "positions_3d", {T3, J, 3}, -2, 2);
      if (p.ConsumeBool()) b.dataset(action, "confidence_2d", {C, T, J}, 0, 1);
      H5Gclose(action);
    }
    if (actions >= 0) H5Gclose(actions);
    H5Gclose(subject);
  }
  H5Gclose(subjects);
}

// In $TMPDIR (.ci/fuzz points it at a scratch directory it removes).
std::string temp_path(const char* what) {
  return (std::filesystem::temp_directory_path() /
          ("liftkit-fuzz-" + std::string(what) + "-" + std::to_string(getpid()) + ".h5"))
      .string();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const bool quiet = (H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr), true);
  (void)quiet;
  static const std::string path = temp_path("in"), copy = temp_path("copy");
  FuzzedDataProvider provider(data, size);
  hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (file < 0) std::abort();
  build(provider, file);
  H5Fclose(file);
  data::Dataset d;
  const bool ok = fuzz::accepts([&] { d = data::read_dataset(path); });
  std::remove(path.c_str());
  if (!ok) return 0;
  data::summarize(d, path);
  try {
    data::write_dataset(d, copy);
    data::read_dataset(copy);
  } catch (const Error& e) {
    fuzz::check(false, "a dataset read_dataset accepted does not write and read back", e.what());
  }
  std::remove(copy.c_str());
  return 0;
}
