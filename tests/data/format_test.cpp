// liftkit-pose format tests: write -> read round trips, the documented types, 2D/3D
// trimming, files written the way h5py writes them, and the summary (fixtures:
// format_fixture.h; validation errors: format_validation_test.cpp; atomic writes and
// predictions: format_io_test.cpp).
#include <gtest/gtest.h>
#include <hdf5.h>

#include "tests/data/format_fixture.h"

namespace liftkit::data {
namespace {

using namespace format_testing;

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
