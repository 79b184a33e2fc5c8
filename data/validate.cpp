// The liftkit-pose consistency checks shared by the reader and the writer: skeleton,
// cameras, array ranks and sizes, finite values, and the 2D/3D length tolerance.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <set>
#include <sstream>

#include "data/dataset.h"
#include "data/hdf5_handles.h"
#include "data/text.h"

namespace liftkit::data {
namespace {

using h5::fail;
using h5::Where;

std::string quoted(const std::string& s) { return "'" + s + "'"; }

// float32 quaternions from other tools are a few 1e-8 off unit norm; 1e-3 allows for
// ones rounded to 4 decimals and still catches zero or scaled quaternions.
constexpr double kQuaternionNormTolerance = 1e-3;

std::string number(float v) {
  if (std::isnan(v)) return "nan";  // not "-nan", whatever the sign bit
  std::ostringstream os;
  os << v;
  return os.str();
}

// The array's values must fill its shape exactly (a hand-built FloatArray may not).
void check_storage(const FloatArray& a, const Where& at) {
  if (a.numel() != static_cast<int64_t>(a.values.size()))
    fail(at, "holds " + std::to_string(a.values.size()) + " values but its shape " +
                 shape_string(a.shape) + " needs " + std::to_string(a.numel()));
}

// `dims[i]` < 0 means "any length"; `letters` names the axes for the message, e.g.
// "[C=2, T, J=17, 2]".
void check_shape(const FloatArray& a, const std::vector<int64_t>& dims, const std::string& letters,
                 const Where& at) {
  check_storage(a, at);
  bool ok = a.rank() == static_cast<int64_t>(dims.size());
  for (size_t i = 0; ok && i < dims.size(); ++i) ok = dims[i] < 0 || a.dim(i) == dims[i];
  if (!ok) fail(at, "expected shape " + letters + ", found " + shape_string(a.shape));
}

void check_camera(const std::string& id, const Camera& cam, const Where& at) {
  if (cam.id != id)
    fail(at, "camera's id field is " + quoted(cam.id) + "; expected its key " + quoted(id));
  if (cam.res_w <= 0 || cam.res_h <= 0)
    fail(at, "attributes 'res_w', 'res_h' are " + std::to_string(cam.res_w) + " x " +
                 std::to_string(cam.res_h) + "; expected a positive image size in pixels");
  auto finite = [&](const char* name, const float* v, size_t n) {
    for (size_t i = 0; i < n; ++i)
      if (!std::isfinite(v[i]))
        fail(at, std::string("attribute '") + name + "' entry " + std::to_string(i) + " is " +
                     number(v[i]) + "; expected a finite number");
  };
  finite("focal_length", cam.focal_length.data(), 2);
  finite("center", cam.center.data(), 2);
  finite("radial_distortion", cam.radial_distortion.data(), 3);
  finite("tangential_distortion", cam.tangential_distortion.data(), 2);
  finite("orientation", cam.orientation.data(), 4);
  finite("translation", cam.translation.data(), 3);
  // Camera maths normalises the quaternion, but one far from unit norm (all zeros, a
  // scale or an axis-angle triple in its place) is no rotation the file meant.
  const auto& q = cam.orientation;
  const double norm = std::sqrt(double(q[0]) * q[0] + double(q[1]) * q[1] +
                                double(q[2]) * q[2] + double(q[3]) * q[3]);
  if (!(std::abs(norm - 1.0) <= kQuaternionNormTolerance))
    fail(at, "attribute 'orientation' is [" + number(q[0]) + ", " + number(q[1]) + ", " +
                 number(q[2]) + ", " + number(q[3]) + "] with norm " + number(float(norm)) +
                 "; expected a unit quaternion (w, x, y, z), norm 1 within " +
                 number(float(kQuaternionNormTolerance)));
  if (!(cam.focal_length[0] > 0 && cam.focal_length[1] > 0))
    fail(at, "attribute 'focal_length' is [" + number(cam.focal_length[0]) + ", " +
                 number(cam.focal_length[1]) + "]; expected positive focal lengths in pixels");
}

// First non-finite (or, with `unit_range`, outside [0, 1]) value among the first `kept`
// frames of an array whose axes are [C, T, J, ...] (`per_camera`) or [T, J, ...].
void check_values(const FloatArray& a, bool per_camera, int64_t kept, bool unit_range,
                  const std::string& subject, const std::string& action,
                  const std::vector<std::string>& cameras, const Where& at) {
  const int64_t cams = per_camera ? a.dim(0) : 1;
  const int64_t frames = per_camera ? a.dim(1) : a.dim(0);
  const int64_t joints = per_camera ? a.dim(2) : a.dim(1);
  const int64_t per_frame = a.numel() / (cams * frames);  // J * (2, 3 or 1)
  for (int64_t c = 0; c < cams; ++c) {
    // The kept frames of one camera are one contiguous run of values.
    const float* first = a.data() + c * frames * per_frame;
    for (int64_t i = 0; i < kept * per_frame; ++i) {
      const float v = first[i];
      if (unit_range ? (v >= 0.0f && v <= 1.0f) : std::isfinite(v)) continue;
      std::string where = "subject " + subject + ", action " + quoted(action);
      if (per_camera) where += ", camera " + quoted(cameras[static_cast<size_t>(c)]);
      where += ", frame " + std::to_string(i / per_frame) + ", joint " +
               std::to_string(i % per_frame / (per_frame / joints));
      fail(at, where + ": value " + number(v) + "; expected " +
                   (unit_range ? "a confidence in [0, 1]" : "finite values"));
    }
  }
}

void check_action(const std::string& subject_name, const Subject& subject, const std::string& name,
                  const Action& action, int64_t J, const Where& at) {
  if (action.cameras.empty())
    fail(at, "attribute 'cameras' is empty; expected the ids of the cameras in keypoints_2d");
  std::set<std::string> seen;
  for (const std::string& id : action.cameras) {
    if (!subject.cameras.count(id))
      fail(at, "attribute 'cameras' lists camera " + quoted(id) + " but /subjects/" + subject_name +
                   "/cameras/" + id +
                   " does not exist; expected a camera group "
                   "for every listed id");
    if (!seen.insert(id).second)
      fail(at, "attribute 'cameras' lists camera " + quoted(id) + " twice");
  }
  const int64_t C = static_cast<int64_t>(action.cameras.size());
  const std::string c_str = std::to_string(C), j_str = std::to_string(J);

  const Where kp_at = at.child("keypoints_2d");
  const FloatArray& kp = action.keypoints_2d;
  check_storage(kp, kp_at);
  if (kp.rank() != 4)
    fail(kp_at, "expected rank 4 [C, T, J, 2], found shape " + shape_string(kp.shape));
  if (kp.dim(0) != C)
    fail(kp_at, "first axis has " + std::to_string(kp.dim(0)) +
                    " cameras but the action's "
                    "'cameras' attribute lists " +
                    c_str + " (" + fmt::format("{}", fmt::join(action.cameras, ", ")) +
                    "); expected one entry per camera");
  check_shape(kp, {C, -1, J, 2}, "[C=" + c_str + ", T, J=" + j_str + ", 2]", kp_at);
  const int64_t T2 = kp.dim(1);
  if (T2 < 1) fail(kp_at, "has no frames; expected T >= 1");

  int64_t kept = T2;
  const Where pos_at = at.child("positions_3d");
  if (action.positions_3d) {
    check_shape(*action.positions_3d, {-1, J, 3}, "[T, J=" + j_str + ", 3]", pos_at);
    const int64_t T3 = action.positions_3d->dim(0);
    if (T3 < 1) fail(pos_at, "has no frames; expected T >= 1");
    kept = std::min(T2, T3);
    if (std::abs(T2 - T3) > kMaxTrimFrames)
      fail(at, "keypoints_2d has " + std::to_string(T2) + " frames but positions_3d has " +
                   std::to_string(T3) + "; expected equal lengths (up to " +
                   std::to_string(kMaxTrimFrames) + " frames apart are trimmed)");
    if (T2 != T3)
      std::cerr << "warning: " << at.file << ": " << at.path << ": keypoints_2d has " << T2
                << " frames but positions_3d has " << T3 << "; keeping the first " << kept << "\n";
  }
  const Where conf_at = at.child("confidence_2d");
  if (action.confidence_2d)
    check_shape(
        *action.confidence_2d, {C, T2, J},
        "[C=" + c_str + ", T=" + std::to_string(T2) + ", J=" + j_str + "] (as keypoints_2d)",
        conf_at);

  check_values(kp, true, kept, false, subject_name, name, action.cameras, kp_at);
  if (action.positions_3d)
    check_values(*action.positions_3d, false, kept, false, subject_name, name, action.cameras,
                 pos_at);
  if (action.confidence_2d)
    check_values(*action.confidence_2d, true, kept, true, subject_name, name, action.cameras,
                 conf_at);
}

// Keeps the first `kept` entries of axis 0 ([T, ...]) or axis 1 ([C, T, ...]), in place.
void trim_frames(FloatArray& a, bool per_camera, int64_t kept) {
  const size_t axis = per_camera ? 1 : 0;
  const int64_t frames = a.dim(axis);
  if (frames == kept) return;
  const int64_t outer = per_camera ? a.dim(0) : 1;
  const int64_t inner = a.numel() / (outer * frames);
  // Moving block c to c * kept * inner never overwrites a block not yet moved.
  for (int64_t c = 0; c < outer; ++c)
    std::copy_n(a.values.begin() + c * frames * inner, kept * inner,
                a.values.begin() + c * kept * inner);
  a.shape[axis] = kept;
  a.values.resize(static_cast<size_t>(a.numel()));
}

}  // namespace

namespace detail {

void check_name(const std::string& name, const std::string& what, const Where& at) {
  if (name.empty() || name == "." || name.find('/') != std::string::npos)
    fail(at, what + " name " + quoted(escaped(name)) + ": expected a non-empty name without '/'");
  // Names end up in tables and JSON: one line, valid UTF-8, no stray spaces (a leading
  // space would make an empty action group, "" before the first space).
  if (const std::string problem = name_text_problem(name); !problem.empty())
    fail(at, what + " name " + quoted(escaped(name)) + " " + problem +
                 "; expected printable UTF-8 without tabs, newlines or leading/trailing spaces");
}

void check_skeleton(const Skeleton& sk, const std::string& source) {
  const Where at{source, "/skeleton"};
  const int J = sk.num_joints();
  if (J == 0) fail(at, "attribute 'parents' is empty; expected one entry per joint");
  const std::string j_str = std::to_string(J);
  if (static_cast<int>(sk.joint_names.size()) != J)
    fail(at, "attribute 'joint_names' has " + std::to_string(sk.joint_names.size()) +
                 " names but 'parents' has " + j_str + " entries; expected one name per joint");
  int roots = 0;
  for (int j = 0; j < J; ++j) {
    const int p = sk.parents[static_cast<size_t>(j)];
    if (p < -1 || p >= J || p == j)
      fail(at, "attribute 'parents' entry " + std::to_string(j) + " is " + std::to_string(p) +
                   "; expected -1 (root) or another joint's index in [0, " + j_str + ")");
    roots += p == -1;
  }
  if (roots != 1)
    fail(at,
         "attribute 'parents' has " + std::to_string(roots) + " roots (-1); expected exactly one");
  for (int j = 0; j < J; ++j) {  // J steps up from any joint must reach the root
    int p = j, steps = 0;
    while (p != -1 && steps++ <= J) p = sk.parents[static_cast<size_t>(p)];
    if (p != -1)
      fail(at,
           "attribute 'parents': joint " + std::to_string(j) + " is on a cycle; expected a tree");
  }
  if (sk.joints_left.size() != sk.joints_right.size())
    fail(at, "attribute 'joints_left' has " + std::to_string(sk.joints_left.size()) +
                 " entries but 'joints_right' has " + std::to_string(sk.joints_right.size()) +
                 "; expected left/right pairs");
  for (const auto& [name, list] :
       {std::pair{"joints_left", &sk.joints_left}, std::pair{"joints_right", &sk.joints_right}})
    for (size_t i = 0; i < list->size(); ++i)
      if ((*list)[i] < 0 || (*list)[i] >= J)
        fail(at, std::string("attribute '") + name + "' entry " + std::to_string(i) + " is " +
                     std::to_string((*list)[i]) + "; expected a joint index in [0, " + j_str + ")");
}

int64_t kept_frames(const Action& action) {
  const int64_t T2 = action.num_frames();
  return action.positions_3d ? std::min(T2, action.positions_3d->dim(0)) : T2;
}

void check_dataset(const Dataset& d, const std::string& source) {
  const Where root{source, "/"};
  if (d.layout.empty())
    fail(root, "attribute 'layout' is empty; expected a layout name such as \"h36m17\"");
  if (!(std::isfinite(d.fps) && d.fps > 0))
    fail(root, "attribute 'fps' is " + std::to_string(d.fps) + "; expected frames per second > 0");
  check_skeleton(d.skeleton, source);
  const int64_t J = d.skeleton.num_joints();
  const Where subjects_at = root.child("subjects");
  for (const auto& [subject_name, subject] : d.subjects) {
    check_name(subject_name, "subject", subjects_at);
    const Where subject_at = subjects_at.child(subject_name);
    const Where cameras_at = subject_at.child("cameras");
    for (const auto& [id, cam] : subject.cameras) {
      check_name(id, "camera", cameras_at);
      check_camera(id, cam, cameras_at.child(id));
    }
    const Where actions_at = subject_at.child("actions");
    for (const auto& [name, action] : subject.actions) {
      check_name(name, "action", actions_at);
      check_action(subject_name, subject, name, action, J, actions_at.child(name));
    }
  }
}

}  // namespace detail

void validate(Dataset& dataset, const std::string& source) {
  detail::check_dataset(dataset, source);  // throws before anything is changed
  for (auto& [subject_name, subject] : dataset.subjects)
    for (auto& [name, action] : subject.actions) {
      const int64_t kept = detail::kept_frames(action);
      trim_frames(action.keypoints_2d, true, kept);
      if (action.positions_3d) trim_frames(*action.positions_3d, false, kept);
      if (action.confidence_2d) trim_frames(*action.confidence_2d, true, kept);
    }
}

}  // namespace liftkit::data
