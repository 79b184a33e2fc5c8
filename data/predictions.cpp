// The predictions writer: per-action 3D predictions and targets in a liftkit-pose-style
// HDF5 file (docs/data-format.md, "Predictions"), written atomically.
#include "data/predictions.h"

#include <cmath>
#include <map>
#include <filesystem>
#include <set>

#include "data/hdf5_handles.h"
#include "data/hdf5_read.h"
#include "data/hdf5_write.h"

namespace liftkit::data {
namespace {

inline constexpr const char* kPredictionsFormat = "liftkit-pose-predictions";
inline constexpr int kPredictionsVersion = 1;

void check_record(const PredictionRecord& r, int64_t J, const h5::Where& at) {
  if (r.cameras.empty())
    h5::fail(at, "attribute 'cameras' is empty; expected one camera id per prediction row");
  const int64_t C = static_cast<int64_t>(r.cameras.size());
  for (const auto& [name, a] :
       {std::pair{"predictions_3d", &r.predictions_3d}, std::pair{"targets_3d", &r.targets_3d}}) {
    if (a == &r.targets_3d && a->empty()) continue;  // no ground truth
    const h5::Where here = at.child(name);
    if (a->numel() != static_cast<int64_t>(a->values.size()))
      h5::fail(here, "holds " + std::to_string(a->values.size()) + " values but its shape " +
                         shape_string(a->shape) + " needs " + std::to_string(a->numel()));
    if (a->rank() != 4 || a->dim(0) != C || a->dim(2) != J || a->dim(3) != 3)
      h5::fail(here, "expected shape [C=" + std::to_string(C) + ", T, J=" + std::to_string(J) +
                         ", 3], found " + shape_string(a->shape));
  }
  if (!r.targets_3d.empty() && r.predictions_3d.shape != r.targets_3d.shape)
    h5::fail(at, "predictions_3d has shape " + shape_string(r.predictions_3d.shape) +
                     " but targets_3d has " + shape_string(r.targets_3d.shape) +
                     "; expected the same shape");
  const int64_t T = r.predictions_3d.rank() == 4 ? r.predictions_3d.dim(1) : 0;
  for (const auto& [name, a] :
       {std::pair{"root_3d", &r.root_3d}, std::pair{"target_root_3d", &r.target_root_3d}}) {
    if (a->empty()) continue;
    const h5::Where here = at.child(name);
    if (a->numel() != static_cast<int64_t>(a->values.size()) || a->rank() != 4 || a->dim(0) != C ||
        a->dim(1) != T || a->dim(2) != 1 || a->dim(3) != 3)
      h5::fail(here, "expected shape [C=" + std::to_string(C) + ", T=" + std::to_string(T) + ", 1, 3], found " +
                         shape_string(a->shape));
  }
  if (!r.target_root_3d.empty() && r.root_3d.empty())
    h5::fail(at.child("target_root_3d"), "is present without root_3d; expected both or neither");
}

}  // namespace

void write_predictions(const std::string& path, const Skeleton& skeleton, double fps,
                       const std::vector<PredictionRecord>& records) {
  // Everything is checked before the temp file is created.
  detail::check_skeleton(skeleton, path);
  if (!(std::isfinite(fps) && fps > 0))
    h5::fail({path, "/"},
             "attribute 'fps' is " + std::to_string(fps) + "; expected frames per second > 0");
  const h5::Where subjects_at{path, "/subjects"};
  std::set<std::pair<std::string, std::string>> seen;
  for (const PredictionRecord& r : records) {
    detail::check_name(r.subject, "subject", subjects_at);
    const h5::Where actions_at = subjects_at.child(r.subject).child("actions");
    detail::check_name(r.action, "action", actions_at);
    const h5::Where at = actions_at.child(r.action);
    if (!seen.insert({r.subject, r.action}).second)
      h5::fail(at, "two prediction records for this subject and action; expected one");
    check_record(r, skeleton.num_joints(), at);
  }

  h5::write_atomically(path, [&](hid_t file) {
    const h5::Where root{path, "/"};
    // The layout is Dataset's default: liftkit's models all use it, and /skeleton says
    // exactly which joints the arrays hold.
    h5::write_header(file, kPredictionsFormat, kPredictionsVersion, Dataset{}.layout, fps, skeleton,
                     root);
    h5::Group subjects = h5::create_group(file, "subjects", root);
    std::map<std::string, std::pair<h5::Group, h5::Group>> open;  // subject -> (group, actions)
    for (const PredictionRecord& r : records) {
      auto it = open.find(r.subject);
      if (it == open.end()) {
        h5::Group s = h5::create_group(subjects.get(), r.subject, subjects_at);
        h5::Group a = h5::create_group(s.get(), "actions", subjects_at.child(r.subject));
        it = open.emplace(r.subject, std::pair{std::move(s), std::move(a)}).first;
      }
      const h5::Where actions_at = subjects_at.child(r.subject).child("actions");
      h5::Group g = h5::create_group(it->second.second.get(), r.action, actions_at);
      const h5::Where at = actions_at.child(r.action);
      h5::write_strings(g.get(), "cameras", r.cameras, at);
      h5::write_float_dataset(g.get(), "predictions_3d", r.predictions_3d, 1,
                              r.predictions_3d.dim(1), at);
      if (!r.targets_3d.empty())
        h5::write_float_dataset(g.get(), "targets_3d", r.targets_3d, 1, r.targets_3d.dim(1), at);
      if (!r.root_3d.empty()) h5::write_float_dataset(g.get(), "root_3d", r.root_3d, 1, r.root_3d.dim(1), at);
      if (!r.target_root_3d.empty())
        h5::write_float_dataset(g.get(), "target_root_3d", r.target_root_3d, 1, r.target_root_3d.dim(1), at);
    }
  });
}

std::string hdf5_format(const std::string& path) {
  h5::QuietErrors quiet;
  h5::File file = h5::open_file(path, "a liftkit-pose or liftkit-pose-predictions file");
  const h5::Where root{path, "/"};
  if (!h5::has_attribute(file.get(), "format"))
    h5::fail(root, "missing attribute 'format'; expected a liftkit-pose or liftkit-pose-predictions file");
  return h5::read_string(file.get(), "format", root);
}

Predictions read_predictions(const std::string& path) {
  const std::string format = hdf5_format(path);
  const h5::Where root{path, "/"};
  if (format != kPredictionsFormat)
    h5::fail(root, "attribute 'format' is \"" + format + "\"; expected \"" + kPredictionsFormat + "\"");
  h5::QuietErrors quiet;
  h5::File file = h5::open_file(path, std::string("a ") + kPredictionsFormat + " file");
  const hid_t f = file.get();
  if (const int v = h5::read_int(f, "version", root); v != kPredictionsVersion)
    h5::fail(root, "attribute 'version' is " + std::to_string(v) + "; expected " +
                       std::to_string(kPredictionsVersion));
  Predictions out;
  out.fps = h5::read_double(f, "fps", root);
  h5::Group sk = h5::open_group(f, "skeleton", root, "joint_names, parents, joints_left, joints_right");
  const h5::Where sk_at = root.child("skeleton");
  out.skeleton.joint_names = h5::read_strings(sk.get(), "joint_names", sk_at);
  out.skeleton.parents = h5::read_ints(sk.get(), "parents", sk_at);
  out.skeleton.joints_left = h5::read_ints(sk.get(), "joints_left", sk_at);
  out.skeleton.joints_right = h5::read_ints(sk.get(), "joints_right", sk_at);
  detail::check_skeleton(out.skeleton, path);
  const h5::Where subjects_at = root.child("subjects");
  h5::Group subjects = h5::open_group(f, "subjects", root, "one group per subject");
  for (const std::string& s : h5::child_names(subjects.get(), subjects_at)) {
    const h5::Where actions_at = subjects_at.child(s).child("actions");
    h5::Group subject = h5::open_group(subjects.get(), s, subjects_at);
    h5::Group actions = h5::open_group(subject.get(), "actions", subjects_at.child(s));
    for (const std::string& a : h5::child_names(actions.get(), actions_at)) {
      const h5::Where at = actions_at.child(a);
      h5::Group g = h5::open_group(actions.get(), a, actions_at);
      PredictionRecord r;
      r.subject = s;
      r.action = a;
      r.cameras = h5::read_strings(g.get(), "cameras", at);
      r.predictions_3d = h5::read_float_dataset(g.get(), "predictions_3d", at);
      if (h5::has_link(g.get(), "targets_3d")) r.targets_3d = h5::read_float_dataset(g.get(), "targets_3d", at);
      if (h5::has_link(g.get(), "root_3d")) r.root_3d = h5::read_float_dataset(g.get(), "root_3d", at);
      if (h5::has_link(g.get(), "target_root_3d"))
        r.target_root_3d = h5::read_float_dataset(g.get(), "target_root_3d", at);
      check_record(r, out.skeleton.num_joints(), at);
      for (float v : r.predictions_3d.values)
        if (!std::isfinite(v)) h5::fail(at.child("predictions_3d"), "holds NaN or infinity; expected finite metres");
      for (float v : r.root_3d.values)
        if (!std::isfinite(v)) h5::fail(at.child("root_3d"), "holds NaN or infinity; expected finite metres");
      out.records.push_back(std::move(r));
    }
  }
  return out;
}

}  // namespace liftkit::data
