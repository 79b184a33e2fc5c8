// liftkit-pose format tests: write -> read round trips, every validation error (each must
// name the file and the HDF5 path), 2D/3D trimming, files written the way h5py writes
// them, atomic writes, the predictions writer, and the summary.
// Fixtures are hand-made (3 joints, 2 subjects, 2 cameras); every value is distinct, so a
// value read from the wrong place cannot pass.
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

namespace liftkit::data {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------- fixtures

Skeleton small_skeleton() {
  Skeleton s;
  s.joint_names = {"Hip", "RHip", "LHip"};
  s.parents = {-1, 0, 0};
  s.joints_left = {2};
  s.joints_right = {1};
  return s;
}

Camera make_camera(const std::string& id, float k) {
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
FloatArray ramp(std::vector<int64_t> shape, float base, float step = 0.5f) {
  FloatArray a(std::move(shape));
  for (size_t i = 0; i < a.values.size(); ++i) a.values[i] = base + step * static_cast<float>(i);
  return a;
}

// C cameras, T frames, 3 joints; confidence in [0, 1].
Action make_action(std::vector<std::string> cams, int64_t T, float base, bool with_3d,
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
Dataset fixture() {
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

Action& walking(Dataset& d) { return d.subjects.at("S1").actions.at("Walking 1"); }

// ---------------------------------------------------------------- comparisons

void expect_same(const FloatArray& a, const FloatArray& b, const std::string& what) {
  EXPECT_EQ(a.shape, b.shape) << what;
  EXPECT_EQ(a.values, b.values) << what;
}

void expect_same(const std::optional<FloatArray>& a, const std::optional<FloatArray>& b,
                 const std::string& what) {
  ASSERT_EQ(a.has_value(), b.has_value()) << what;
  if (a) expect_same(*a, *b, what);
}

void expect_same(const Dataset& a, const Dataset& b) {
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
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a liftkit::Error";
  return "";
}

void expect_mentions(const std::string& msg, const std::vector<std::string>& needles) {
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

Id open_object(hid_t loc, const std::string& name) {
  return Id(H5Oopen(loc, name.c_str(), H5P_DEFAULT), H5Oclose);
}

void put_attr(hid_t obj, const std::string& name, hid_t file_type, hid_t mem_type, const void* data,
              std::vector<hsize_t> dims) {
  if (H5Aexists(obj, name.c_str()) > 0) H5Adelete(obj, name.c_str());
  Id space(dims.empty() ? H5Screate(H5S_SCALAR)
                        : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
           H5Sclose);
  Id attr(H5Acreate2(obj, name.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  EXPECT_GE(H5Awrite(attr, mem_type, data), 0) << name;
}

// Variable-length strings (h5py's str); scalar when `scalar`.
void put_vlen_strings(hid_t obj, const std::string& name, const std::vector<std::string>& v,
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
void put_fixed_strings(hid_t obj, const std::string& name, const std::vector<std::string>& v,
                       size_t size, bool scalar = false, H5T_str_t pad = H5T_STR_NULLPAD) {
  Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, size);
  H5Tset_strpad(type, pad);
  std::string buf(size * v.size(), pad == H5T_STR_SPACEPAD ? ' ' : '\0');
  for (size_t i = 0; i < v.size(); ++i) buf.replace(i * size, v[i].size(), v[i]);
  put_attr(obj, name, type, type, buf.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

void put_doubles(hid_t obj, const std::string& name, const std::vector<double>& v,
                 bool scalar = false) {
  put_attr(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

void put_int64s(hid_t obj, const std::string& name, const std::vector<long long>& v,
                bool scalar = false) {
  put_attr(obj, name, H5T_STD_I64LE, H5T_NATIVE_LLONG, v.data(),
           scalar ? std::vector<hsize_t>{} : std::vector<hsize_t>{v.size()});
}

// Replaces (or creates) a dataset; `gzip` stores it chunked and compressed as h5py's
// compression="gzip" does.
void put_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims,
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

void put_floats(hid_t loc, const std::string& name, const FloatArray& a) {
  put_dataset(loc, name, std::vector<hsize_t>(a.shape.begin(), a.shape.end()), H5T_IEEE_F32LE,
              H5T_NATIVE_FLOAT, a.data());
}

// Opens `path` read-write, lets `edit` change it, closes it.
void edit_file(const std::string& path, const std::function<void(hid_t)>& edit) {
  Id file(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose);
  edit(file);
}

std::vector<std::string> get_strings(hid_t obj, const std::string& name) {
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

std::vector<double> get_doubles(hid_t obj, const std::string& name) {
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  Id space(H5Aget_space(attr), H5Sclose);
  std::vector<double> out(static_cast<size_t>(H5Sget_simple_extent_npoints(space)));
  EXPECT_GE(H5Aread(attr, H5T_NATIVE_DOUBLE, out.data()), 0) << name;
  return out;
}

FloatArray get_dataset(hid_t loc, const std::string& name) {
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

// ---------------------------------------------------------------- basics

TEST(ShapeString, FormatsDimsInOrder) {
  EXPECT_EQ(shape_string({3, 100, 17, 2}), "[3, 100, 17, 2]");
  EXPECT_EQ(shape_string({7}), "[7]");
  EXPECT_EQ(shape_string({}), "[]");
}

TEST_F(FormatTest, RoundTripKeepsEveryValue) {
  const Dataset original = fixture();
  const std::string p = path("round trip.h5");
  write_dataset(original, p);
  const Dataset back = read_dataset(p);
  expect_same(original, back);
  // The optional parts really were optional on disk.
  EXPECT_FALSE(back.subjects.at("S9").actions.at("Inference clip").positions_3d);
  EXPECT_FALSE(back.subjects.at("S1").actions.at("SittingDown").confidence_2d);
  EXPECT_EQ(listing(), std::set<std::string>{"round trip.h5"});
}

TEST_F(FormatTest, RoundTripSkeletonWithoutLeftRightPairs) {
  Dataset d = fixture();
  d.skeleton.joints_left.clear();
  d.skeleton.joints_right.clear();
  write_dataset(d, path("a.h5"));
  expect_same(d, read_dataset(path("a.h5")));
}

TEST_F(FormatTest, WriterUsesTheDocumentedTypes) {
  const std::string p = good_file();
  Id file(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  {
    Id attr(H5Aopen(file, "format", H5P_DEFAULT), H5Aclose);
    Id type(H5Aget_type(attr), H5Tclose);
    EXPECT_GT(H5Tis_variable_str(type), 0);
    EXPECT_EQ(H5Tget_cset(type), H5T_CSET_UTF8);
    EXPECT_EQ(get_strings(file, "format"), std::vector<std::string>{"liftkit-pose"});
    EXPECT_EQ(get_doubles(file, "version"), std::vector<double>{1.0});
    EXPECT_EQ(get_doubles(file, "fps"), std::vector<double>{50.0});
  }
  Id action = open_object(file, "/subjects/S1/actions/Walking 1");
  EXPECT_EQ(get_strings(action, "cameras"), (std::vector<std::string>{"cam_a", "cam_b"}));
  Id ds(H5Dopen2(action, "keypoints_2d", H5P_DEFAULT), H5Dclose);
  Id type(H5Dget_type(ds), H5Tclose);
  EXPECT_GT(H5Tequal(type, H5T_IEEE_F32LE), 0);
  Dataset want = fixture();
  expect_same(get_dataset(action, "keypoints_2d"), walking(want).keypoints_2d, "keypoints_2d");
  Id cam = open_object(file, "/subjects/S9/cameras/cam_b");
  EXPECT_EQ(get_doubles(cam, "translation"), (std::vector<double>{1.8f, -4.9f * 2.5f, 1.57f}));
}

// ---------------------------------------------------------------- in-memory validation

struct MemoryCase {
  std::string name;
  std::function<void(Dataset&)> breaks;
  std::vector<std::string> mentions;  // the HDF5 path first, then what the message explains
};

std::vector<MemoryCase> memory_cases() {
  const std::string walk = "/subjects/S1/actions/Walking 1";
  return {
      {"BadFps", [](Dataset& d) { d.fps = 0; }, {"/: attribute 'fps'", "> 0"}},
      {"EmptyLayout", [](Dataset& d) { d.layout = ""; }, {"/: attribute 'layout'"}},
      {"JointNamesCount",
       [](Dataset& d) { d.skeleton.joint_names.pop_back(); },
       {"/skeleton: attribute 'joint_names' has 2 names", "'parents' has 3"}},
      {"ParentOutOfRange",
       [](Dataset& d) { d.skeleton.parents[2] = 3; },
       {"/skeleton: attribute 'parents' entry 2 is 3", "[0, 3)"}},
      {"NoRoot", [](Dataset& d) { d.skeleton.parents[0] = 1; }, {"/skeleton", "0 roots"}},
      {"Cycle",
       [](Dataset& d) {
         d.skeleton.parents = {-1, 2, 1};
       },
       {"/skeleton", "cycle"}},
      {"LeftRightLengths",
       [](Dataset& d) { d.skeleton.joints_left.push_back(0); },
       {"/skeleton: attribute 'joints_left' has 2 entries", "'joints_right' has 1"}},
      {"LeftOutOfRange",
       [](Dataset& d) { d.skeleton.joints_left[0] = -1; },
       {"/skeleton: attribute 'joints_left' entry 0 is -1"}},
      {"RightOutOfRange",
       [](Dataset& d) { d.skeleton.joints_right[0] = 3; },
       {"/skeleton: attribute 'joints_right' entry 0 is 3"}},
      {"SubjectNameWithSlash",
       [](Dataset& d) { d.subjects["S/2"] = d.subjects.at("S9"); },
       {"/subjects", "'S/2'"}},
      {"CameraIdField",
       [](Dataset& d) { d.subjects.at("S9").cameras.at("cam_b").id = "cam_x"; },
       {"/subjects/S9/cameras/cam_b", "'cam_x'"}},
      {"CameraResolution",
       [](Dataset& d) { d.subjects.at("S9").cameras.at("cam_a").res_h = 0; },
       {"/subjects/S9/cameras/cam_a: attributes 'res_w', 'res_h'"}},
      {"CameraNaN",
       [](Dataset& d) { d.subjects.at("S1").cameras.at("cam_a").translation[1] = NAN; },
       {"/subjects/S1/cameras/cam_a: attribute 'translation' entry 1"}},
      {"CameraZeroQuaternion",  // issue 9, D10: passed, then train/eval hit an internal check
       [](Dataset& d) { d.subjects.at("S9").cameras.at("cam_b").orientation = {0, 0, 0, 0}; },
       {"/subjects/S9/cameras/cam_b: attribute 'orientation' is [0, 0, 0, 0] with norm 0",
        "expected a unit quaternion"}},
      {"CameraScaledQuaternion",
       [](Dataset& d) {
         d.subjects.at("S1").cameras.at("cam_a").orientation = {1.0f, -1.0f, 1.0f, -1.0f};
       },
       {"/subjects/S1/cameras/cam_a: attribute 'orientation'", "with norm 2", "within 0.001"}},
      // issue 9, D12: names that would break tables or JSON.
      {"ActionNameWithTab",
       [](Dataset& d) { d.subjects.at("S1").actions["Walk\t2"] = walking(d); },
       {"/subjects/S1/actions: action name 'Walk\\t2' contains a tab (byte 4)"}},
      {"ActionNameWithNewline",
       [](Dataset& d) { d.subjects.at("S1").actions["Walk\n2"] = walking(d); },
       {"/subjects/S1/actions: action name 'Walk\\n2' contains a newline"}},
      {"ActionNameNotUtf8",
       [](Dataset& d) { d.subjects.at("S1").actions["Walk\xff 2"] = walking(d); },
       {"/subjects/S1/actions: action name 'Walk\\xff 2' byte 4 (0xff) is not valid UTF-8"}},
      {"ActionNameTruncatedUtf8",
       [](Dataset& d) { d.subjects.at("S1").actions["Gr\xc3"] = walking(d); },
       {"/subjects/S1/actions: action name", "byte 2 (0xc3) is not valid UTF-8"}},
      {"ActionNameLeadingSpace",
       [](Dataset& d) { d.subjects.at("S1").actions[" Walking 2"] = walking(d); },
       {"/subjects/S1/actions: action name ' Walking 2' starts with a space"}},
      {"SubjectNameTrailingSpace",
       [](Dataset& d) { d.subjects["S9 "] = d.subjects.at("S9"); },
       {"/subjects: subject name 'S9 ' ends with a space"}},
      {"CameraIdControlCharacter",
       [](Dataset& d) {
         Subject& s = d.subjects.at("S9");
         s.cameras["cam\x7f"] = s.cameras.at("cam_a");
         s.cameras["cam\x7f"].id = "cam\x7f";
       },
       {"/subjects/S9/cameras: camera name 'cam\\x7f' contains control character U+007F"}},
      {"CameraWithoutGroup",
       [](Dataset& d) { walking(d).cameras[1] = "cam_z"; },
       {walk + ": attribute 'cameras' lists camera 'cam_z'", "/subjects/S1/cameras/cam_z"}},
      {"CameraListedTwice",
       [](Dataset& d) { walking(d).cameras[1] = "cam_a"; },
       {walk + ": attribute 'cameras' lists camera 'cam_a' twice"}},
      {"NoCameras",
       [](Dataset& d) { walking(d).cameras.clear(); },
       {walk + ": attribute 'cameras' is empty"}},
      {"CameraCountMismatch",
       [](Dataset& d) { walking(d).cameras.pop_back(); },
       {walk + "/keypoints_2d: first axis has 2 cameras", "lists 1 (cam_a)"}},
      {"KeypointsRank",
       [](Dataset& d) {
         walking(d).keypoints_2d.shape = {2, 6, 6};
       },
       {walk + "/keypoints_2d: expected rank 4", "[2, 6, 6]"}},
      {"KeypointsJoints",
       [](Dataset& d) {
         walking(d).keypoints_2d.shape = {2, 9, 2, 2};
       },
       {walk + "/keypoints_2d: expected shape [C=2, T, J=3, 2]", "[2, 9, 2, 2]"}},
      {"KeypointsLastAxis",
       [](Dataset& d) {
         walking(d).keypoints_2d.shape = {2, 4, 3, 3};
       },
       {walk + "/keypoints_2d: expected shape [C=2, T, J=3, 2]", "[2, 4, 3, 3]"}},
      {"KeypointsStorage",
       [](Dataset& d) { walking(d).keypoints_2d.values.pop_back(); },
       {walk + "/keypoints_2d: holds 71 values", "needs 72"}},
      {"PositionsJoints",
       [](Dataset& d) {
         walking(d).positions_3d->shape = {9, 2, 3};
       },
       {walk + "/positions_3d: expected shape [T, J=3, 3]", "[9, 2, 3]"}},
      {"PositionsRank",
       [](Dataset& d) {
         walking(d).positions_3d->shape = {6, 9};
       },
       {walk + "/positions_3d: expected shape [T, J=3, 3]", "[6, 9]"}},
      {"ConfidenceShape",
       [](Dataset& d) {
         walking(d).confidence_2d->shape = {2, 3, 6};
       },
       {walk + "/confidence_2d: expected shape [C=2, T=6, J=3]", "[2, 3, 6]"}},
      {"ConfidenceRange",
       [](Dataset& d) { walking(d).confidence_2d->values[(1 * 6 + 1) * 3 + 1] = 1.5f; },
       {walk + "/confidence_2d", "camera 'cam_b', frame 1, joint 1: value 1.5", "[0, 1]"}},
      {"KeypointsNaN",
       [](Dataset& d) {  // camera 1, frame 4, joint 2, y
         walking(d).keypoints_2d.values[((1 * 6 + 4) * 3 + 2) * 2 + 1] = NAN;
       },
       {walk + "/keypoints_2d", "subject S1, action 'Walking 1', camera 'cam_b', frame 4, joint 2",
        "nan", "expected finite values"}},
      {"PositionsInf",
       [](Dataset& d) {  // frame 3, joint 1, z
         walking(d).positions_3d->values[(3 * 3 + 1) * 3 + 2] = -INFINITY;
       },
       {walk + "/positions_3d", "subject S1, action 'Walking 1', frame 3, joint 1", "inf"}},
      {"LengthsBeyondTolerance",
       [](Dataset& d) {
         walking(d).positions_3d = ramp({6 + kMaxTrimFrames + 1, 3, 3}, 0);
       },
       {walk + ": keypoints_2d has 6 frames but positions_3d has 12", "expected equal lengths"}},
  };
}

void PrintTo(const MemoryCase& c, std::ostream* os) { *os << c.name; }

class MemoryValidation : public FormatTest, public ::testing::WithParamInterface<MemoryCase> {};

TEST_P(MemoryValidation, WriteRefusesAndNamesFileAndPath) {
  Dataset d = fixture();
  GetParam().breaks(d);
  const std::string p = path("broken.h5");
  const std::string msg = error_of([&] { write_dataset(d, p); });
  expect_mentions(msg, {p + ": "});
  expect_mentions(msg, GetParam().mentions);
  EXPECT_TRUE(listing().empty()) << "nothing may be left behind";
  // validate() itself reports the same, naming the source it is given.
  const std::string msg2 = error_of([&] { validate(d, "memory.h5"); });
  expect_mentions(msg2, {"memory.h5: " + GetParam().mentions[0]});
}

INSTANTIATE_TEST_SUITE_P(Format, MemoryValidation, ::testing::ValuesIn(memory_cases()),
                         [](const auto& info) { return info.param.name; });

// ---------------------------------------------------------------- on-disk validation

struct FileCase {
  std::string name;
  std::function<void(hid_t)> breaks;  // edits a good file
  std::vector<std::string> mentions;
};

std::vector<FileCase> file_cases() {
  const std::string walk = "/subjects/S1/actions/Walking 1";
  auto del_attr = [](std::string obj, std::string name) {
    return [=](hid_t f) {
      Id o = open_object(f, obj);
      EXPECT_GE(H5Adelete(o, name.c_str()), 0);
    };
  };
  auto del_link = [](std::string link) {
    return [=](hid_t f) { EXPECT_GE(H5Ldelete(f, link.c_str(), H5P_DEFAULT), 0); };
  };
  return {
      {"MissingFormat", del_attr("/", "format"), {"/: missing attribute 'format'", "liftkit-pose"}},
      {"WrongFormat",
       [](hid_t f) { put_vlen_strings(f, "format", {"other-format"}, true); },
       {"/: attribute 'format' is \"other-format\"", "expected \"liftkit-pose\""}},
      {"WrongVersion",
       [](hid_t f) { put_int64s(f, "version", {2}, true); },
       {"/: attribute 'version' is 2", "expected 1"}},
      {"VersionIsAString",
       [](hid_t f) { put_vlen_strings(f, "version", {"1"}, true); },
       {"/: attribute 'version': expected an integer, found string"}},
      {"MissingFps", del_attr("/", "fps"), {"/: missing attribute 'fps'"}},
      {"MissingSkeleton", del_link("/skeleton"), {"/skeleton: missing group"}},
      {"MissingParents",
       del_attr("/skeleton", "parents"),
       {"/skeleton: missing attribute 'parents'"}},
      {"MissingJointNames",
       del_attr("/skeleton", "joint_names"),
       {"/skeleton: missing attribute 'joint_names'", "strings"}},
      {"ParentsAsFloats",
       [](hid_t f) {
         Id o = open_object(f, "/skeleton");
         put_doubles(o, "parents", {-1, 0, 0});
       },
       {"/skeleton: attribute 'parents': expected integers, found floating-point"}},
      {"JointNamesCount",
       [](hid_t f) {
         Id o = open_object(f, "/skeleton");
         put_vlen_strings(o, "joint_names", {"a", "b", "c", "d"});
       },
       {"/skeleton: attribute 'joint_names' has 4 names"}},
      {"MissingSubjects", del_link("/subjects"), {"/subjects: missing group"}},
      {"SubjectIsADataset",
       [](hid_t f) {
         float v = 1;
         put_dataset(f, "/subjects/S5", {1}, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, &v);
       },
       {"/subjects/S5: is not a group"}},
      {"MissingCameras", del_link("/subjects/S1/cameras"), {"/subjects/S1/cameras: missing group"}},
      {"MissingActions", del_link("/subjects/S9/actions"), {"/subjects/S9/actions: missing group"}},
      {"MissingFocalLength",
       del_attr("/subjects/S1/cameras/cam_a", "focal_length"),
       {"/subjects/S1/cameras/cam_a: missing attribute 'focal_length'", "2 numbers"}},
      {"FocalLengthCount",
       [](hid_t f) {
         Id o = open_object(f, "/subjects/S1/cameras/cam_a");
         put_doubles(o, "focal_length", {1, 2, 3});
       },
       {"/subjects/S1/cameras/cam_a: attribute 'focal_length': expected 2 numbers, found 3"}},
      {"MissingResW",
       del_attr("/subjects/S9/cameras/cam_b", "res_w"),
       {"/subjects/S9/cameras/cam_b: missing attribute 'res_w'"}},
      {"MissingActionCameras", del_attr(walk, "cameras"), {walk + ": missing attribute 'cameras'"}},
      {"MissingKeypoints",
       del_link(walk + "/keypoints_2d"),
       {walk + "/keypoints_2d: missing dataset"}},
      {"KeypointsAreIntegers",
       [=](hid_t f) {
         std::vector<int> v(2 * 6 * 3 * 2, 1);
         Id a = open_object(f, walk);
         put_dataset(a, "keypoints_2d", {2, 6, 3, 2}, H5T_STD_I32LE, H5T_NATIVE_INT, v.data());
       },
       {walk + "/keypoints_2d: expected a floating-point dataset, found integer"}},
      {"KeypointsRank",
       [=](hid_t f) {
         Id a = open_object(f, walk);
         put_floats(a, "keypoints_2d", ramp({2, 6, 6}, 0));
       },
       {walk + "/keypoints_2d: expected rank 4", "[2, 6, 6]"}},
      {"CameraGroupMissing",
       del_link("/subjects/S1/cameras/cam_a"),
       {walk + ": attribute 'cameras' lists camera 'cam_a'",
        "/subjects/S1/cameras/cam_a does not exist"}},
      {"CameraCountMismatch",
       [=](hid_t f) {
         Id a = open_object(f, walk);
         put_vlen_strings(a, "cameras", {"cam_a"});
       },
       {walk + "/keypoints_2d: first axis has 2 cameras"}},
      {"ConfidenceShape",
       [=](hid_t f) {
         Id a = open_object(f, walk);
         put_floats(a, "confidence_2d", ramp({2, 5, 3}, 0, 0));
       },
       {walk + "/confidence_2d: expected shape [C=2, T=6, J=3]", "[2, 5, 3]"}},
      {"PositionsJoints",
       [=](hid_t f) {
         Id a = open_object(f, walk);
         put_floats(a, "positions_3d", ramp({6, 4, 3}, 0));
       },
       {walk + "/positions_3d: expected shape [T, J=3, 3]"}},
      {"LengthsBeyondTolerance",
       [=](hid_t f) {
         Id a = open_object(f, walk);
         put_floats(a, "positions_3d", ramp({20, 3, 3}, 0));
       },
       {walk + ": keypoints_2d has 6 frames but positions_3d has 20"}},
      {"KeypointsNaN",
       [=](hid_t f) {  // S9 "Inference clip": camera 1 (cam_b), frame 3, joint 0
         FloatArray kp = ramp({2, 5, 3, 2}, 7);
         kp.values[((1 * 5 + 3) * 3 + 0) * 2] = NAN;
         Id a = open_object(f, "/subjects/S9/actions/Inference clip");
         put_floats(a, "keypoints_2d", kp);
       },
       {"/subjects/S9/actions/Inference clip/keypoints_2d",
        "subject S9, action 'Inference clip', camera 'cam_b', frame 3, joint 0"}},
  };
}

void PrintTo(const FileCase& c, std::ostream* os) { *os << c.name; }

class FileValidation : public FormatTest, public ::testing::WithParamInterface<FileCase> {};

TEST_P(FileValidation, ReadRefusesAndNamesFileAndPath) {
  const std::string p = good_file();
  edit_file(p, GetParam().breaks);
  const std::string msg = error_of([&] { read_dataset(p); });
  expect_mentions(msg, {p + ": "});
  expect_mentions(msg, GetParam().mentions);
}

INSTANTIATE_TEST_SUITE_P(Format, FileValidation, ::testing::ValuesIn(file_cases()),
                         [](const auto& info) { return info.param.name; });

TEST_F(FormatTest, ReadRefusesMissingAndNonHdf5Files) {
  const std::string missing = path("nope.h5");
  expect_mentions(error_of([&] { read_dataset(missing); }), {missing + ": no such file"});
  const std::string text = path("notes.h5");
  std::ofstream(text) << "not hdf5\n";
  expect_mentions(error_of([&] { read_dataset(text); }), {text + ": not an HDF5 file"});
}

// ---------------------------------------------------------------- trimming

TEST_F(FormatTest, ReaderTrimsLongerPositionsWithAWarning) {
  const std::string p = good_file();
  const FloatArray longer = ramp({6 + 2, 3, 3}, 1000, 0.125f);  // same first 6 frames as fixture
  edit_file(p, [&](hid_t f) {
    Id a = open_object(f, "/subjects/S1/actions/Walking 1");
    put_floats(a, "positions_3d", longer);
  });
  ::testing::internal::CaptureStderr();
  const Dataset d = read_dataset(p);
  const std::string warning = ::testing::internal::GetCapturedStderr();
  expect_mentions(warning, {"warning: " + p + ": /subjects/S1/actions/Walking 1",
                            "keypoints_2d has 6 frames but positions_3d has 8", "first 6"});
  expect_same(d, fixture());  // trimmed back to exactly the fixture
}

TEST_F(FormatTest, ValidateTrimsLongerKeypointsPerCamera) {
  Dataset d = fixture();
  Action& a = walking(d);
  a.keypoints_2d = ramp({2, 6 + kMaxTrimFrames, 3, 2}, 0);  // at the tolerance: still trimmed
  a.confidence_2d = ramp({2, 6 + kMaxTrimFrames, 3}, 0, 1.0f / 128);
  const FloatArray kp = a.keypoints_2d, conf = a.confidence_2d.value();
  ::testing::internal::CaptureStderr();
  validate(d, "memory.h5");
  expect_mentions(::testing::internal::GetCapturedStderr(), {"warning: memory.h5", "first 6"});
  ASSERT_EQ(a.keypoints_2d.shape, (std::vector<int64_t>{2, 6, 3, 2}));
  ASSERT_EQ(a.confidence_2d->shape, (std::vector<int64_t>{2, 6, 3}));
  const int64_t T = 6 + kMaxTrimFrames;
  for (int64_t c = 0; c < 2; ++c)
    for (int64_t t = 0; t < 6; ++t)
      for (int64_t j = 0; j < 3; ++j) {
        EXPECT_EQ(a.keypoints_2d.values[((c * 6 + t) * 3 + j) * 2 + 1],
                  kp.values[((c * T + t) * 3 + j) * 2 + 1]);
        EXPECT_EQ(a.confidence_2d->values[(c * 6 + t) * 3 + j], conf.values[(c * T + t) * 3 + j]);
      }
  EXPECT_EQ(a.positions_3d->shape, (std::vector<int64_t>{6, 3, 3}));
}

TEST_F(FormatTest, WriterStoresTheTrimmedLengths) {
  Dataset d = fixture();
  walking(d).keypoints_2d = ramp({2, 9, 3, 2}, 0);
  walking(d).confidence_2d = ramp({2, 9, 3}, 0, 1.0f / 64);
  // A NaN in a frame that trimming drops is not an error.
  walking(d).keypoints_2d.values.back() = NAN;
  Dataset trimmed = d;
  ::testing::internal::CaptureStderr();
  validate(trimmed, "memory.h5");
  write_dataset(d, path("t.h5"));
  const std::string warnings = ::testing::internal::GetCapturedStderr();
  expect_mentions(warnings, {"warning: " + path("t.h5"), "keypoints_2d has 9 frames"});
  ::testing::internal::CaptureStderr();
  const Dataset back = read_dataset(path("t.h5"));
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "") << "the file is already consistent";
  expect_same(trimmed, back);
}

// ---------------------------------------------------------------- h5py conventions

// What the converter's h5py writes: vlen str, numpy bytes (fixed, null-padded), int64 and
// float64 attributes, scalar or 1-element, float64 and gzip-compressed datasets, and
// extra attributes/datasets this version does not know.
TEST_F(FormatTest, ReadsH5pyConventions) {
  const std::string p = path("h5py.h5");
  const Dataset want = fixture();
  {
    Id f(H5Fcreate(p.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    put_fixed_strings(f, "format", {"liftkit-pose"}, 12, true);
    put_int64s(f, "version", {1});  // 1-element array
    put_fixed_strings(f, "layout", {"test3"}, 8, true, H5T_STR_SPACEPAD);
    put_int64s(f, "fps", {50}, true);  // an integer fps still reads as 50.0
    put_vlen_strings(f, "creator", {"an unknown attribute"}, true);
    Id sk(H5Gcreate2(f, "skeleton", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
    put_fixed_strings(sk, "joint_names", {"Hip", "RHip", "LHip"}, 8);
    put_int64s(sk, "parents", {-1, 0, 0});
    put_int64s(sk, "joints_left", {2});
    put_int64s(sk, "joints_right", {1});
    Id lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    H5Pset_create_intermediate_group(lcpl, 1);  // as h5py's create_group("subjects/S1")
    for (const auto& [sname, s] : want.subjects) {
      for (const auto& [id, c] : s.cameras) {
        const std::string g = "subjects/" + sname + "/cameras/" + id;
        Id cg(H5Gcreate2(f, g.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
        put_int64s(cg, "res_w", {c.res_w}, true);
        put_int64s(cg, "res_h", {c.res_h});
        auto d = [](auto arr) { return std::vector<double>(arr.begin(), arr.end()); };
        put_doubles(cg, "focal_length", d(c.focal_length));
        put_doubles(cg, "center", d(c.center));
        put_doubles(cg, "radial_distortion", d(c.radial_distortion));
        put_doubles(cg, "tangential_distortion", d(c.tangential_distortion));
        put_doubles(cg, "orientation", d(c.orientation));
        put_doubles(cg, "translation", d(c.translation));
      }
      for (const auto& [aname, a] : s.actions) {
        const std::string g = "subjects/" + sname + "/actions/" + aname;
        Id ag(H5Gcreate2(f, g.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
        put_vlen_strings(ag, "cameras", a.cameras, false, H5T_CSET_ASCII);
        auto put64 = [&](const std::string& name, const FloatArray& x, bool gzip) {
          std::vector<double> v(x.values.begin(), x.values.end());
          put_dataset(ag, name, std::vector<hsize_t>(x.shape.begin(), x.shape.end()),
                      H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v.data(), gzip);
        };
        put64("keypoints_2d", a.keypoints_2d, false);
        if (a.positions_3d) put64("positions_3d", *a.positions_3d, true);
        if (a.confidence_2d) put64("confidence_2d", *a.confidence_2d, true);
        put64("extra_unknown_dataset", a.keypoints_2d, false);
      }
    }
  }
  expect_same(want, read_dataset(p));
}

// The same through h5py itself (python3-h5py is a test dependency: its absence is a failure).
TEST_F(FormatTest, ReadsAFileWrittenByH5py) {
  ASSERT_EQ(std::system(LIFTKIT_PYTHON " -c 'import h5py' > /dev/null 2>&1"), 0)
      << LIFTKIT_PYTHON " cannot import h5py; .ci/install installs python3-h5py";
  const std::string p = path("by_h5py.h5"), script = path("write.py");
  std::ofstream(script) << R"(import sys, h5py, numpy as np
with h5py.File(sys.argv[1], "w") as f:
    f.attrs["format"] = "liftkit-pose"
    f.attrs["version"] = 1
    f.attrs["layout"] = "h36m17"
    f.attrs["fps"] = 50.0
    sk = f.create_group("skeleton")
    sk.attrs["joint_names"] = ["Hip", "RHip", "LHip"]
    sk.attrs["parents"] = [-1, 0, 0]
    sk.attrs["joints_left"] = [2]
    sk.attrs["joints_right"] = [1]
    c = f.create_group("subjects/S1/cameras/54138969")
    c.attrs["res_w"] = 1000
    c.attrs["res_h"] = np.int32(1002)
    c.attrs["focal_length"] = [1145.0494384765625, 1143.7811279296875]
    c.attrs["center"] = np.array([512.54150390625, 515.4514770507812], dtype=np.float32)
    c.attrs["radial_distortion"] = [-0.2, 0.24, -0.0025]
    c.attrs["tangential_distortion"] = [-0.0015, -0.0009]
    c.attrs["orientation"] = [0.1407056450843811, -0.1500701755285263, -0.755240797996521, 0.6223280429840088]
    c.attrs["translation"] = [1.841, 4.955, 1.563]
    a = f.create_group("subjects/S1/actions/Walking 1")
    a.attrs["cameras"] = [b"54138969"]
    t = np.arange(4 * 3 * 3, dtype=np.float64).reshape(4, 3, 3) / 8
    a.create_dataset("positions_3d", data=t)
    a.create_dataset("keypoints_2d", data=(t[None, :, :, :2] * 100).astype(np.float32), compression="gzip")
)";
  ASSERT_EQ(std::system((LIFTKIT_PYTHON " '" + script + "' '" + p + "'").c_str()), 0);
  const Dataset d = read_dataset(p);
  EXPECT_EQ(d.layout, "h36m17");
  EXPECT_EQ(d.fps, 50.0);
  EXPECT_EQ(d.skeleton.joint_names, (std::vector<std::string>{"Hip", "RHip", "LHip"}));
  EXPECT_EQ(d.skeleton.parents, (std::vector<int>{-1, 0, 0}));
  const Camera& c = d.subjects.at("S1").cameras.at("54138969");
  EXPECT_EQ(c.res_w, 1000);
  EXPECT_EQ(c.res_h, 1002);
  EXPECT_EQ(c.focal_length[0], 1145.0494384765625f);
  EXPECT_EQ(c.center[1], 515.4514770507812f);
  EXPECT_EQ(c.translation[2], 1.563f);
  const Action& a = d.subjects.at("S1").actions.at("Walking 1");
  EXPECT_EQ(a.cameras, std::vector<std::string>{"54138969"});
  ASSERT_EQ(a.keypoints_2d.shape, (std::vector<int64_t>{1, 4, 3, 2}));
  ASSERT_EQ(a.positions_3d->shape, (std::vector<int64_t>{4, 3, 3}));
  EXPECT_EQ(a.positions_3d->values[5], 5.0f / 8);
  EXPECT_EQ(a.keypoints_2d.values[(3 * 3 + 2) * 2 + 1], 100.0f * ((3 * 3 + 2) * 3 + 1) / 8);
}

// ---------------------------------------------------------------- atomic writes

// issue 9, D19: a FIFO with no writer made the reader block forever in open().
TEST_F(FormatTest, ReadRefusesAFifoWithoutBlocking) {
  const std::string p = path("pipe.h5");
  ASSERT_EQ(::mkfifo(p.c_str(), 0600), 0);
  expect_mentions(error_of([&] { read_dataset(p); }),
                  {p + ": is a named pipe (FIFO), not a regular file"});
  expect_mentions(error_of([&] { read_predictions(p); }), {p + ": is a named pipe (FIFO)"});
  expect_mentions(error_of([&] { hdf5_format(p); }), {p + ": is a named pipe (FIFO)"});
  expect_mentions(error_of([&] { read_dataset(dir_.string()); }),
                  {dir_.string() + ": is a directory, not a regular file"});
}

// issue 9, D2: a full disk while writing gave the right error, then a segfault at exit
// (HDF5 1.10 cannot close a file whose metadata flush failed; its atexit crashed). The
// write runs in a child with RLIMIT_FSIZE (EFBIG, SIGXFSZ ignored), which then exits
// normally, running HDF5's exit-time clean-up.
TEST_F(FormatTest, FullDiskFailsCleanlyAndExitsWithoutCrashing) {
  Dataset big = fixture();
  // ~400 actions of small arrays: many metadata objects, so the failure hits a flush.
  for (int i = 0; i < 400; ++i)
    big.subjects.at("S1").actions["Walking " + std::to_string(100 + i)] = walking(big);
  const std::string p = path("full.h5");
  for (const rlim_t limit : {rlim_t{4096}, rlim_t{64 * 1024}}) {
    std::fflush(nullptr);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      std::signal(SIGXFSZ, SIG_IGN);
      const rlimit lim{limit, limit};
      ::setrlimit(RLIMIT_FSIZE, &lim);
      int code = 4;  // no error: wrong
      try {
        write_dataset(big, p);
      } catch (const Error& e) {
        const std::string msg = e.what();
        code = msg.find(p + ": cannot write: File too large") != std::string::npos ? 3 : 5;
        if (code != 3) std::fprintf(stderr, "unexpected message: %s\n", e.what());
      }
      std::exit(code);  // not _exit: HDF5's atexit clean-up must run
    }
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status)) << "limit " << limit << ": child died of signal "
                                   << (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    EXPECT_EQ(WEXITSTATUS(status), 3) << "limit " << limit;
    EXPECT_TRUE(listing().empty()) << "nothing may be left behind";
  }
  write_dataset(big, p);  // and without the limit it works
  EXPECT_EQ(read_dataset(p).subjects.at("S1").actions.size(), big.subjects.at("S1").actions.size());
}

TEST_F(FormatTest, FailedWriteLeavesTheExistingFileIntact) {
  const std::string p = good_file();
  Dataset bad = fixture();
  bad.fps = 25;
  walking(bad).keypoints_2d.values[0] = NAN;
  expect_mentions(error_of([&] { write_dataset(bad, p); }), {p + ": "});
  expect_same(read_dataset(p), fixture());
  EXPECT_EQ(listing(), std::set<std::string>{"good.h5"});
}

TEST_F(FormatTest, FailedRenameRemovesTheTempFile) {
  // A directory where the file should go: the temp file is written, the rename fails.
  const std::string p = path("taken");
  fs::create_directory(p);
  std::ofstream(path("taken/keep.txt")) << "x";
  expect_mentions(error_of([&] { write_dataset(fixture(), p); }), {p + ": cannot rename"});
  EXPECT_EQ(listing(), std::set<std::string>{"taken"});
  EXPECT_TRUE(fs::exists(path("taken/keep.txt")));
}

TEST_F(FormatTest, WriteIntoAMissingDirectoryFails) {
  const std::string p = path("no/such/dir/x.h5");
  expect_mentions(error_of([&] { write_dataset(fixture(), p); }), {p + ": cannot create"});
  EXPECT_TRUE(listing().empty());
}

TEST_F(FormatTest, WriteReplacesAnExistingFile) {
  const std::string p = good_file();
  Dataset d = fixture();
  d.fps = 25;
  d.subjects.erase("S9");
  write_dataset(d, p);
  expect_same(read_dataset(p), d);
  EXPECT_EQ(listing(), std::set<std::string>{"good.h5"});
}

// ---------------------------------------------------------------- predictions

std::vector<PredictionRecord> prediction_records() {
  return {
      {"S9", "Walking 1", {"cam_a", "cam_b"}, ramp({2, 4, 3, 3}, 0.25f), ramp({2, 4, 3, 3}, -9.0f)},
      {"S9", "Sitting", {"cam_b"}, ramp({1, 7, 3, 3}, 3.0f), ramp({1, 7, 3, 3}, 5.0f)},
      {"S11", "Walking 1", {"cam_a"}, ramp({1, 2, 3, 3}, 8.0f), ramp({1, 2, 3, 3}, 1.0f)}};
}

TEST_F(FormatTest, PredictionsRoundTripThroughTheCApi) {
  const std::string p = path("predictions.h5");
  const std::vector<PredictionRecord> records = prediction_records();
  write_predictions(p, small_skeleton(), 50.0, records);
  EXPECT_EQ(listing(), std::set<std::string>{"predictions.h5"});
  Id f(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  EXPECT_EQ(get_strings(f, "format"), std::vector<std::string>{"liftkit-pose-predictions"});
  EXPECT_EQ(get_doubles(f, "version"), std::vector<double>{1});
  EXPECT_EQ(get_doubles(f, "fps"), std::vector<double>{50});
  EXPECT_EQ(get_strings(f, "layout"), std::vector<std::string>{"h36m17"});
  Id sk = open_object(f, "/skeleton");
  EXPECT_EQ(get_strings(sk, "joint_names"), small_skeleton().joint_names);
  EXPECT_EQ(get_doubles(sk, "parents"), (std::vector<double>{-1, 0, 0}));
  for (const PredictionRecord& r : records) {
    Id g = open_object(f, "/subjects/" + r.subject + "/actions/" + r.action);
    EXPECT_EQ(get_strings(g, "cameras"), r.cameras);
    expect_same(get_dataset(g, "predictions_3d"), r.predictions_3d, r.subject + r.action);
    expect_same(get_dataset(g, "targets_3d"), r.targets_3d, r.subject + r.action);
  }
}

TEST_F(FormatTest, PredictionsAreCheckedBeforeWriting) {
  const std::string p = path("predictions.h5");
  write_predictions(p, small_skeleton(), 50.0, prediction_records());
  struct Case {
    std::function<void(std::vector<PredictionRecord>&)> breaks;
    std::vector<std::string> mentions;
  };
  const std::string walk = "/subjects/S9/actions/Walking 1";
  const std::vector<Case> cases = {
      {[](auto& r) {
         r[0].targets_3d = ramp({2, 5, 3, 3}, 0);
       },
       {walk + ": predictions_3d has shape [2, 4, 3, 3] but targets_3d has [2, 5, 3, 3]"}},
      {[](auto& r) {
         r[0].predictions_3d = ramp({2, 4, 17, 3}, 0);
       },
       {walk + "/predictions_3d: expected shape [C=2, T, J=3, 3]"}},
      {[](auto& r) { r[0].cameras.pop_back(); }, {walk + "/predictions_3d: expected shape [C=1"}},
      {[](auto& r) { r[0].targets_3d.values.pop_back(); }, {walk + "/targets_3d: holds 71 values"}},
      {[](auto& r) { r.push_back(r[0]); }, {walk + ": two prediction records"}},
      {[](auto& r) { r[1].action = "a/b"; }, {"/subjects/S9/actions: action name 'a/b'"}},
  };
  for (const Case& c : cases) {
    std::vector<PredictionRecord> records = prediction_records();
    c.breaks(records);
    const std::string msg =
        error_of([&] { write_predictions(p, small_skeleton(), 25.0, records); });
    expect_mentions(msg, {p + ": "});
    expect_mentions(msg, c.mentions);
  }
  Skeleton broken = small_skeleton();
  broken.parents[1] = 7;
  expect_mentions(error_of([&] { write_predictions(p, broken, 50.0, prediction_records()); }),
                  {p + ": /skeleton: attribute 'parents' entry 1 is 7"});
  // The first file is still there, unchanged, and nothing else is.
  EXPECT_EQ(listing(), std::set<std::string>{"predictions.h5"});
  Id f(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  EXPECT_EQ(get_doubles(f, "fps"), std::vector<double>{50});
}

// ---------------------------------------------------------------- summary

TEST_F(FormatTest, SummaryCountsSubjectsActionsSequencesAndFrames) {
  Dataset d = fixture();
  d.subjects.at("S9").actions["Long"] = make_action({"cam_a"}, 1234, 0, true, false);
  const std::string s = summarize(d, "data/x.h5");
  expect_mentions(s,
                  {"data/x.h5", "liftkit-pose v1, layout test3", "fps       50",
                   "3 (1 left/right pairs): Hip RHip LHip", "Walking 1", "Inference clip", "1,234",
                   // S1: 6 + 4 frames over 2 actions; S9: 5 + 1234 over 2.
                   "S1             2      10     0.2 s  2: cam_a cam_b",
                   "S9             2   1,239    24.8 s  2: cam_a cam_b",
                   "2 subjects, 4 actions (1 2D only), 6 sequences (action x camera)",
                   "1,249 frames = 25.0 s per camera"});
  // Per-action table: S1 lacks "Long"; S9's "Inference clip" has no 3D.
  expect_mentions(s, {"Inference clip   -     5*", "Long             -  1,234"});
}

}  // namespace
}  // namespace liftkit::data

namespace {

TEST(NaturalLess, OrdersSubjectsAsPeopleCount) {
  liftkit::data::NaturalLess less;
  EXPECT_TRUE(less("S1", "S5"));
  EXPECT_TRUE(less("S9", "S11"));
  EXPECT_FALSE(less("S11", "S9"));
  EXPECT_FALSE(less("S5", "S5"));
  EXPECT_TRUE(less("S", "S1"));
  EXPECT_TRUE(less("S1", "T0"));
  EXPECT_TRUE(less("S01", "S001"));  // equal value: distinct strings still ordered
  EXPECT_FALSE(less("S001", "S01"));
  liftkit::data::Dataset d;
  for (const char* s : {"S11", "S1", "S9", "S5"}) d.subjects[s];
  std::vector<std::string> order;
  for (const auto& [name, subject] : d.subjects) order.push_back(name);
  EXPECT_EQ(order, (std::vector<std::string>{"S1", "S5", "S9", "S11"}));
}

}  // namespace
