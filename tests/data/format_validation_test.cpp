// liftkit-pose format tests: every validation error of the writer (in memory) and the reader (on disk), each naming the file and the HDF5 path.
#include <gtest/gtest.h>
#include <hdf5.h>

#include "tests/data/format_fixture.h"

namespace liftkit::data {
namespace {

using namespace format_testing;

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

}  // namespace
}  // namespace liftkit::data
