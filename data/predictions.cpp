// The predictions writer: per-action 3D predictions and targets in a liftkit-pose-style
// HDF5 file (docs/data-format.md, "Predictions"), written atomically.
#include "data/predictions.h"

#include <cmath>
#include <map>
#include <set>

#include "data/hdf5_handles.h"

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
    const h5::Where here = at.child(name);
    if (a->numel() != static_cast<int64_t>(a->values.size()))
      h5::fail(here, "holds " + std::to_string(a->values.size()) + " values but its shape " +
                         shape_string(a->shape) + " needs " + std::to_string(a->numel()));
    if (a->rank() != 4 || a->dim(0) != C || a->dim(2) != J || a->dim(3) != 3)
      h5::fail(here, "expected shape [C=" + std::to_string(C) + ", T, J=" + std::to_string(J) +
                         ", 3], found " + shape_string(a->shape));
  }
  if (r.predictions_3d.shape != r.targets_3d.shape)
    h5::fail(at, "predictions_3d has shape " + shape_string(r.predictions_3d.shape) +
                     " but targets_3d has " + shape_string(r.targets_3d.shape) +
                     "; expected the same shape");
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
      h5::write_float_dataset(g.get(), "targets_3d", r.targets_3d, 1, r.targets_3d.dim(1), at);
    }
  });
}

}  // namespace liftkit::data
