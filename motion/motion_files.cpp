#include "motion/motion_files.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "data/dataset.h"
#include "core/error.h"
#include "data/predictions.h"
#include "data/sampler.h"

namespace liftkit::motion {
namespace {

// `wanted` among `names`, or the only name when `wanted` is empty.
std::string choose(const std::vector<std::string>& names, const std::string& wanted, const std::string& what,
                   const std::string& option, const std::string& path) {
  if (wanted.empty()) {
    if (names.size() == 1) return names.front();
    throw UsageError(fmt::format("{}: holds {} {}s ({}); pick one with {}", path, names.size(), what,
                                 fmt::join(names, ", "), option));
  }
  if (std::find(names.begin(), names.end(), wanted) == names.end())
    throw UsageError(fmt::format("{}: no {} \"{}\"; it holds {}", path, what, wanted, fmt::join(names, ", ")));
  return wanted;
}

template <class Map>
std::vector<std::string> keys(const Map& m) {
  std::vector<std::string> out;
  for (const auto& kv : m) out.push_back(kv.first);
  return out;
}

}  // namespace

PositionsSource load_positions(const std::string& path, const std::string& subject, const std::string& action,
                               const std::string& camera) {
  const std::string format = data::hdf5_format(path);
  PositionsSource out;
  if (format == data::kFormatName) {
    const data::Dataset d = data::read_dataset(path);
    const std::string s = choose(keys(d.subjects), subject, "subject", "--subject", path);
    const auto& actions = d.subjects.at(s).actions;
    const std::string a = choose(keys(actions), action, "action", "--action", path);
    const data::Action& act = actions.at(a);
    if (!act.positions_3d)
      throw Error(fmt::format("{}: {} / {} has no positions_3d (a 2D-only file); run liftkit infer on it instead",
                              path, s, a));
    if (!camera.empty())
      throw UsageError("--camera applies to predictions files (camera frame); positions_3d is in the world frame");
    out.positions = *act.positions_3d;
    out.frame = PositionFrame::WorldZUp;
    out.fps = d.fps;
    out.description = fmt::format("{} / {} (world frame)", s, a);
  } else {
    const data::Predictions p = data::read_predictions(path);
    std::vector<std::string> subjects, actions;
    for (const auto& r : p.records)
      if (std::find(subjects.begin(), subjects.end(), r.subject) == subjects.end()) subjects.push_back(r.subject);
    const std::string s = choose(subjects, subject, "subject", "--subject", path);
    for (const auto& r : p.records)
      if (r.subject == s) actions.push_back(r.action);
    const std::string a = choose(actions, action, "action", "--action", path);
    const auto& r = *std::find_if(p.records.begin(), p.records.end(),
                                  [&](const auto& x) { return x.subject == s && x.action == a; });
    const std::string c = choose(r.cameras, camera, "camera", "--camera", path);
    const int64_t ci = std::find(r.cameras.begin(), r.cameras.end(), c) - r.cameras.begin();
    const int64_t T = r.predictions_3d.dim(1), J = r.predictions_3d.dim(2);
    out.positions = data::FloatArray({T, J, 3});
    std::copy_n(r.predictions_3d.values.begin() + ci * T * J * 3, T * J * 3, out.positions.values.begin());
    if (!r.root_3d.empty()) {  // [C, T, 1, 3]: absolute positions
      const float* root = r.root_3d.values.data() + ci * T * 3;
      for (int64_t t = 0; t < T; ++t)
        for (int64_t j = 0; j < J; ++j)
          for (int d = 0; d < 3; ++d) out.positions.values[static_cast<size_t>((t * J + j) * 3 + d)] += root[t * 3 + d];
      out.has_trajectory = true;
    }
    out.frame = PositionFrame::CameraYDown;
    out.fps = p.fps;
    out.description = fmt::format("{} / {} / camera {} (camera frame)", s, a, c);
  }
  if (out.positions.rank() != 3 || out.positions.dim(1) != 17 || out.positions.dim(2) != 3)
    throw Error(fmt::format("{}: expected 17-joint positions [T, 17, 3], found [{}]", path,
                            fmt::join(out.positions.shape, ", ")));
  if (out.positions.dim(0) == 0)
    throw Error(fmt::format("{}: {} has 0 frames; expected at least one frame of positions", path, out.description));
  // Metres: a value beyond the data's bound is a unit or export bug, not a motion to write.
  const auto& v = out.positions.values;
  for (size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]) || std::fabs(v[i]) > data::kMaxAbsValue)
      throw Error(fmt::format("{}: {}: coordinate {} of joint {} in frame {} is {}; expected positions in metres, "
                              "finite and within +-{:g}",
                              path, out.description, "xyz"[i % 3], i / 3 % 17, i / 51, v[i], data::kMaxAbsValue));
  return out;
}

}  // namespace liftkit::motion
