// The liftkit-pose format tests' fixtures: hand-made datasets (3 joints, 2 subjects, 2
// cameras; every value distinct, so a value read from the wrong place cannot pass),
// comparisons, raw HDF5 editing from the test side, and the FormatTest base with a
// directory of its own. Shared by format_test.cpp, format_validation_test.cpp and
// format_io_test.cpp.
#pragma once

#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <set>

#include "data/array.h"
#include "data/dataset.h"
#include "core/error.h"
#include "data/predictions.h"

namespace liftkit::data::format_testing {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- fixtures

inline Skeleton small_skeleton() {
  Skeleton s;
  s.joint_names = {"Hip", "RHip", "LHip"};
  s.parents = {-1, 0, 0};
  s.joints_left = {2};
  s.joints_right = {1};
  return s;
}

inline Camera make_camera(const std::string& id, float k) {
  Camera c;
  c.id = id;
  c.res_w = 1000;
  c.res_h = 1002;
  c.focal_length = {1145.0f + k, 1144.5f + k};
  c.center = {512.5f + k, 515.25f};
  c.radial_distortion = {-0.2f, 0.25f * k, -0.001f};
  c.tangential_distortion = {-0.0018f, 0.0005f * k};
  c.orientation = {0.5f, -0.5f, 0.5f, -0.5f};
  c.translation = {1.8f, -4.9f * k, 1.57f};
  return c;
}

// Values base, base + step, ...: distinct, exactly representable.
inline FloatArray ramp(std::vector<int64_t> shape, float base, float step = 0.5f) {
  FloatArray a(std::move(shape));
  for (size_t i = 0; i < a.values.size(); ++i) a.values[i] = base + step * static_cast<float>(i);
  return a;
}

// C cameras, T frames, 3 joints; confidence in [0, 1].
inline Action make_action(std::vector<std::string> cams, int64_t T, float base, bool with_3d,
                   bool with_conf) {
  Action a;
  const int64_t C = static_cast<int64_t>(cams.size());
  a.cameras = std::move(cams);
  a.keypoints_2d = ramp({C, T, 3, 2}, 100.0f + base);
  if (with_3d) a.positions_3d = ramp({T, 3, 3}, base, 0.125f);
  if (with_conf) a.confidence_2d = ramp({C, T, 3}, 0.0f, 1.0f / 64);
  return a;
}

// S1: "Walking 1" (2 cameras, 3D, confidence), "SittingDown" (1 camera, 3D);
// S9: "Inference clip" (2 cameras, 2D only, confidence).
inline Dataset fixture() {
  Dataset d;
  d.layout = "test3";
  d.fps = 50.0;
  d.skeleton = small_skeleton();
  for (const std::string s : {"S1", "S9"}) {
    const float k = s == "S1" ? 1.0f : 2.0f;
    d.subjects[s].cameras["cam_a"] = make_camera("cam_a", k);
    d.subjects[s].cameras["cam_b"] = make_camera("cam_b", k + 0.5f);
  }
  d.subjects["S1"].actions["Walking 1"] = make_action({"cam_a", "cam_b"}, 6, 1000, true, true);
  d.subjects["S1"].actions["SittingDown"] = make_action({"cam_b"}, 4, 2000, true, false);
  d.subjects["S9"].actions["Inference clip"] =
      make_action({"cam_a", "cam_b"}, 5, 3000, false, true);
  return d;
}

inline Action& walking(Dataset& d) { return d.subjects.at("S1").actions.at("Walking 1"); }

// ---------------------------------------------------------------- comparisons

inline void expect_same(const FloatArray& a, const FloatArray& b, const std::string& what) {
  EXPECT_EQ(a.shape, b.shape) << what;
  EXPECT_EQ(a.values, b.values) << what;
}

inline void expect_same(const std::optional<FloatArray>& a, const std::optional<FloatArray>& b,
                 const std::string& what) {
  ASSERT_EQ(a.has_value(), b.has_value()) << what;
  if (a) expect_same(*a, *b, what);
}

inline void expect_same(const Dataset& a, const Dataset& b) {
  EXPECT_EQ(a.layout, b.layout);
  EXPECT_EQ(a.fps, b.fps);
  EXPECT_EQ(a.skeleton.joint_names, b.skeleton.joint_names);
  EXPECT_EQ(a.skeleton.parents, b.skeleton.parents);
  EXPECT_EQ(a.skeleton.joints_left, b.skeleton.joints_left);
  EXPECT_EQ(a.skeleton.joints_right, b.skeleton.joints_right);
  ASSERT_EQ(a.subjects.size(), b.subjects.size());
  for (const auto& [name, sa] : a.subjects) {
    ASSERT_TRUE(b.subjects.count(name)) << name;
    const Subject& sb = b.subjects.at(name);
    ASSERT_EQ(sa.cameras.size(), sb.cameras.size()) << name;
    for (const auto& [id, ca] : sa.cameras) {
      ASSERT_TRUE(sb.cameras.count(id)) << id;
      const Camera& cb = sb.cameras.at(id);
      EXPECT_EQ(ca.id, cb.id);
      EXPECT_EQ(ca.res_w, cb.res_w);
      EXPECT_EQ(ca.res_h, cb.res_h);
      EXPECT_EQ(ca.focal_length, cb.focal_length);
      EXPECT_EQ(ca.center, cb.center);
      EXPECT_EQ(ca.radial_distortion, cb.radial_distortion);
      EXPECT_EQ(ca.tangential_distortion, cb.tangential_distortion);
      EXPECT_EQ(ca.orientation, cb.orientation);
      EXPECT_EQ(ca.translation, cb.translation);
    }
    ASSERT_EQ(sa.actions.size(), sb.actions.size()) << name;
    for (const auto& [action, aa] : sa.actions) {
      ASSERT_TRUE(sb.actions.count(action)) << action;
      const Action& ab = sb.actions.at(action);
      const std::string what = name + "/" + action;
      EXPECT_EQ(aa.cameras, ab.cameras) << what;
      expect_same(aa.keypoints_2d, ab.keypoints_2d, what + " keypoints_2d");
      expect_same(aa.positions_3d, ab.positions_3d, what + " positions_3d");
      expect_same(aa.confidence_2d, ab.confidence_2d, what + " confidence_2d");
    }
  }
}

// The message of the liftkit::Error that `f` throws ("" and a failure if none).
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a liftkit::Error";
  return "";
}

inline void expect_mentions(const std::string& msg, const std::vector<std::string>& needles) {
  for (const std::string& n : needles)
    EXPECT_NE(msg.find(n), std::string::npos) << "\"" << n << "\" missing from: " << msg;
}

// ---------------------------------------------------------------- raw HDF5 (test side)

// Minimal owner for test-side handles (the library's wrappers are private to data/).
struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  Id(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) { EXPECT_GE(i, 0) << "HDF5 call failed"; }
  Id(const Id&) = delete;
  ~Id() {
    if (id >= 0) close(id);
  }
  operator hid_t() const { return id; }
};

inline Id open_object(hid_t loc, const std::string& name) {
  return Id(H5Oopen(loc, name.c_str(), H5P_DEFAULT), H5Oclose);
}

inline void put_attr(hid_t obj, const std::string& name, hid_t file_type, hid_t mem_type, const void* data,
              std::vector<hsize_t> dims) {
  if (H5Aexists(obj, name.c_str()) > 0) H5Adelete(obj, name.c_str());
  Id space(dims.empty() ? H5Screate(H5S_SCALAR)
                        : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
           H5Sclose);
  Id attr(H5Acreate2(obj, name.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  EXPECT_GE(H5Awrite(attr, mem_type, data), 0) << name;
}

// Variable-length strings (h5py's str); scalar when `scalar`.
inline void put_vlen_strings(hid_t obj, const std::string& name, const std::vector<std::string>& v,
                      bool scalar = false, H5T_cset_t cset = H5T_CSET_UTF8) {
  Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, H5T_VARIABLE);
  H5Tset_cset(type, cset);
  std::vector<const char*> ptrs;
  for (const std::string& s : v) ptrs.push_back(s.c_str());
  put_attr(obj, name, type, type, ptrs.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

// Fixed-length strings of `size` bytes (numpy bytes: null-padded, ASCII).
inline void put_fixed_strings(hid_t obj, const std::string& name, const std::vector<std::string>& v,
                       size_t size, bool scalar = false, H5T_str_t pad = H5T_STR_NULLPAD) {
  Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, size);
  H5Tset_strpad(type, pad);
  std::string buf(size * v.size(), pad == H5T_STR_SPACEPAD ? ' ' : '\0');
  for (size_t i = 0; i < v.size(); ++i) buf.replace(i * size, v[i].size(), v[i]);
  put_attr(obj, name, type, type, buf.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

inline void put_doubles(hid_t obj, const std::string& name, const std::vector<double>& v,
                 bool scalar = false) {
  put_attr(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

inline void put_int64s(hid_t obj, const std::string& name, const std::vector<long long>& v,
                bool scalar = false) {
  put_attr(obj, name, H5T_STD_I64LE, H5T_NATIVE_LLONG, v.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

// Replaces (or creates) a dataset; `gzip` stores it chunked and compressed as h5py's
// compression="gzip" does.
inline void put_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims,
                 hid_t file_type, hid_t mem_type, const void* data, bool gzip = false) {
  if (H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0) H5Ldelete(loc, name.c_str(), H5P_DEFAULT);
  Id space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
  Id plist(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  if (gzip) {
    H5Pset_chunk(plist, static_cast<int>(dims.size()), dims.data());
    H5Pset_deflate(plist, 4);
  }
  Id ds(H5Dcreate2(loc, name.c_str(), file_type, space, H5P_DEFAULT, plist, H5P_DEFAULT), H5Dclose);
  EXPECT_GE(H5Dwrite(ds, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), 0) << name;
}

inline void put_floats(hid_t loc, const std::string& name, const FloatArray& a) {
  put_dataset(loc, name, std::vector<hsize_t>(a.shape.begin(), a.shape.end()), H5T_IEEE_F32LE,
              H5T_NATIVE_FLOAT, a.data());
}

// Opens `path` read-write, lets `edit` change it, closes it.
inline void edit_file(const std::string& path, const std::function<void(hid_t)>& edit) {
  Id file(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose);
  edit(file);
}

inline std::vector<std::string> get_strings(hid_t obj, const std::string& name) {
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  Id space(H5Aget_space(attr), H5Sclose);
  Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, H5T_VARIABLE);
  std::vector<char*> ptrs(static_cast<size_t>(H5Sget_simple_extent_npoints(space)));
  EXPECT_GE(H5Aread(attr, type, ptrs.data()), 0) << name;
  std::vector<std::string> out(ptrs.begin(), ptrs.end());
  H5Dvlen_reclaim(type, space, H5P_DEFAULT, ptrs.data());
  return out;
}

inline std::vector<double> get_doubles(hid_t obj, const std::string& name) {
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  Id space(H5Aget_space(attr), H5Sclose);
  std::vector<double> out(static_cast<size_t>(H5Sget_simple_extent_npoints(space)));
  EXPECT_GE(H5Aread(attr, H5T_NATIVE_DOUBLE, out.data()), 0) << name;
  return out;
}

inline FloatArray get_dataset(hid_t loc, const std::string& name) {
  Id ds(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose);
  Id space(H5Dget_space(ds), H5Sclose);
  std::vector<hsize_t> dims(static_cast<size_t>(H5Sget_simple_extent_ndims(space)));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  FloatArray a(std::vector<int64_t>(dims.begin(), dims.end()));
  EXPECT_GE(H5Dread(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.data()), 0) << name;
  return a;
}

// ---------------------------------------------------------------- test base

class FormatTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string(info->test_suite_name()) + "_" + info->name();
    for (char& c : name)
      if (c == '/') c = '_';
    dir_ = fs::temp_directory_path() / ("liftkit_format_" + std::to_string(getpid()) + "_" + name);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // Tests that corrupt files on purpose do not want HDF5's own trace on stderr.
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string path(const std::string& name) const { return (dir_ / name).string(); }

  // Names of the files in the test's directory.
  std::set<std::string> listing() const {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_)) names.insert(e.path().filename().string());
    return names;
  }

  // A valid file holding fixture(), for the tests that then break it.
  std::string good_file() {
    const std::string p = path("good.h5");
    write_dataset(fixture(), p);
    return p;
  }

  fs::path dir_;
};

}  // namespace liftkit::data::format_testing
