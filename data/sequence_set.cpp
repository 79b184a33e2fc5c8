// Sequences prepared once for training and evaluation, as VideoPose3D's run.py fetch():
// selected subjects/actions/cameras, 2D normalised, 3D in the camera frame and
// root-relative, downsampled and subset, packed frame after frame (see sampler.h).
#include "data/sampler.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <set>

#include "data/camera.h"
#include "core/error.h"

namespace liftkit::data {
namespace {

// "S1, S5" for messages; "(none)" for an empty list.
std::string list_or_none(const std::vector<std::string>& items) {
  return items.empty() ? "(none)" : fmt::format("{}", fmt::join(items, ", "));
}

// FNV-1a and splitmix64: the same values on every platform and standard library (std::hash
// is implementation-defined), so a subset window depends only on the seed and the names.
uint64_t fnv1a(const std::string& text) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : text) h = (h ^ c) * 0x100000001b3ULL;
  return h;
}
uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Source frames kept from a T-frame sequence: first, first + stride, ... (count of them).
struct FrameRange {
  int64_t first = 0, count = 0;
};

// As fetch(): downsampling keeps frames 0, k, 2k, ...; a subset keeps m = round(T/k * f)
// strided frames from a window of m*k frames whose start is drawn from the seed. The draw
// hashes subject and action only, so all cameras of an action keep the same moments in
// time (VideoPose3D gets the same effect by hashing the sequence length).
FrameRange select_frames(int64_t frames, const SplitOptions& split, const std::string& subject,
                         const std::string& action) {
  const int64_t k = split.downsample;
  if (split.subset >= 1.0) return {0, (frames + k - 1) / k};
  const int64_t m = std::max<int64_t>(1, std::llround(static_cast<double>(frames / k) * split.subset));
  const int64_t span = std::min(frames, m * k);  // m * k > T only when T < k (then m = 1)
  const uint64_t h = splitmix64(split.seed ^ fnv1a(subject + '\n' + action));
  return {static_cast<int64_t>(h % static_cast<uint64_t>(frames - span + 1)), m};
}


}  // namespace

bool matches_action_prefix(const std::string& action, const std::vector<std::string>& prefixes) {
  if (prefixes.empty()) return true;
  return std::any_of(prefixes.begin(), prefixes.end(),
                     [&](const std::string& p) { return action.compare(0, p.size(), p) == 0; });
}

void check_split_subjects(const Dataset& dataset, const std::vector<std::string>& subjects,
                          const std::string& source) {
  std::vector<std::string> available;
  for (const auto& entry : dataset.subjects) available.push_back(entry.first);
  std::set<std::string> seen;
  for (const auto& name : subjects) {
    if (!dataset.subjects.count(name))
      throw Error(fmt::format("{}: subject '{}' not found; available subjects: {}", source, name,
                              list_or_none(available)));
    if (!seen.insert(name).second)
      throw Error(fmt::format("{}: subject '{}' is listed twice in the split", source, name));
  }
}

int64_t SequenceSet::total_frames() const {
  int64_t total = 0;
  for (const auto& s : sequences) total += s.frames;
  return total;
}

SequenceSet prepare_sequences(const Dataset& dataset, const SplitOptions& split,
                              const std::string& source) {
  if (split.downsample < 1)
    throw Error(fmt::format("{}: downsample must be >= 1, got {}", source, split.downsample));
  if (!(split.subset > 0.0 && split.subset <= 1.0))
    throw Error(fmt::format("{}: subset must be in (0, 1], got {}", source, split.subset));
  const Skeleton& skeleton = dataset.skeleton;
  const int J = skeleton.num_joints();
  if (skeleton.joints_left.size() != skeleton.joints_right.size())
    throw Error(fmt::format("{}: skeleton has {} left joints but {} right joints", source,
                            skeleton.joints_left.size(), skeleton.joints_right.size()));

  check_split_subjects(dataset, split.subjects, source);

  // Pass 1: pick the sequences and their frames, so the packed arrays are sized once.
  struct Pick {
    const std::string *subject, *action;
    const Action* data;
    const Camera* camera;
    size_t camera_index;
    FrameRange range;
  };
  std::vector<Pick> picks;
  bool all_have_3d = true;
  int64_t total = 0;
  for (const auto& subject_name : split.subjects) {
    const Subject& subject = dataset.subjects.at(subject_name);
    for (const auto& [action_name, action] : subject.actions) {
      if (!matches_action_prefix(action_name, split.action_prefixes)) continue;
      if (!split.action_names.empty() &&
          std::find(split.action_names.begin(), split.action_names.end(), action_name) ==
              split.action_names.end())
        continue;
      if (!action.positions_3d) {
        if (split.require_3d)
          throw Error(fmt::format("{}: subject '{}', action '{}' has no positions_3d, but 3D "
                                  "targets are required", source, subject_name, action_name));
        all_have_3d = false;
      }
      // validate() checks these; repeated here because packing trusts them blindly.
      const int64_t frames = action.num_frames();
      const FloatArray& kp = action.keypoints_2d;
      const bool kp_ok = kp.rank() == 4 && kp.dim(0) == static_cast<int64_t>(action.cameras.size()) &&
                         kp.dim(2) == J && kp.dim(3) == 2;
      const bool pos_ok = !action.positions_3d ||
                          action.positions_3d->shape == std::vector<int64_t>{frames, J, 3};
      if (!kp_ok || !pos_ok)
        throw Error(fmt::format("{}: subject '{}', action '{}': expected keypoints_2d [{}, T, {}, 2] "
                                "and positions_3d [T, {}, 3], got {} and {}", source, subject_name,
                                action_name, action.cameras.size(), J, J, shape_string(kp.shape),
                                action.positions_3d ? shape_string(action.positions_3d->shape) : "none"));
      if (frames <= 0) continue;
      const FrameRange range = select_frames(frames, split, subject_name, action_name);
      for (size_t c = 0; c < action.cameras.size(); ++c) {
        const auto camera = subject.cameras.find(action.cameras[c]);
        if (camera == subject.cameras.end())
          throw Error(fmt::format("{}: subject '{}', action '{}' uses camera '{}', which the "
                                  "subject does not define", source, subject_name, action_name,
                                  action.cameras[c]));
        picks.push_back({&subject_name, &action_name, &action, &camera->second, c, range});
        total += range.count;
      }
    }
  }
  if (picks.empty())
    throw Error(fmt::format("{}: the split selects no sequences (subjects: {}; action prefixes: {})",
                            source, list_or_none(split.subjects),
                            split.action_prefixes.empty() ? "all" : list_or_none(split.action_prefixes)));

  // Pass 2: fill. Without require_3d, 3D is still prepared when every selected action has it
  // (as fetch() does), so evaluation can use it; otherwise the targets stay empty.
  SequenceSet set;
  set.num_joints = J;
  set.joints_left = skeleton.joints_left;
  set.joints_right = skeleton.joints_right;
  const bool with_3d = all_have_3d && split.read_3d;  // all or nothing: the packed arrays cannot have holes
  set.inputs_2d.resize(static_cast<size_t>(total * J * 2));
  if (with_3d) {
    set.targets_3d.resize(static_cast<size_t>(total * J * 3));
    set.root_3d.resize(static_cast<size_t>(total * 3));
  }
  std::vector<float> world;
  int64_t offset = 0;
  for (const Pick& p : picks) {
    const int64_t T = p.range.count, k = split.downsample;
    LIFTKIT_ASSERT(p.range.first + (T - 1) * k < p.data->num_frames(), "frame range past the end");
    LIFTKIT_ASSERT(offset + T <= std::numeric_limits<int32_t>::max(), "too many frames for a chunk index");
    set.sequences.push_back(
        {*p.subject, *p.action, p.data->cameras[p.camera_index], offset, T, normalized_intrinsics(*p.camera)});

    // keypoints_2d: [C, T, J, 2] pixels -> [T, J, 2] normalised.
    const int64_t all_frames = p.data->num_frames();
    const float* kp = p.data->keypoints_2d.data() +
                      static_cast<int64_t>(p.camera_index) * all_frames * J * 2;
    float* in = set.inputs_2d.data() + offset * J * 2;
    for (int64_t t = 0; t < T; ++t)
      std::memcpy(in + t * J * 2, kp + (p.range.first + t * k) * J * 2, sizeof(float) * J * 2);
    normalize_screen_coordinates(in, static_cast<size_t>(T * J), p.camera->res_w, p.camera->res_h);

    if (with_3d) {
      // positions_3d: [T, J, 3] world -> camera frame, then root-relative with the root kept.
      const float* pos = p.data->positions_3d->data();
      world.resize(static_cast<size_t>(T * J * 3));
      for (int64_t t = 0; t < T; ++t)
        std::memcpy(world.data() + t * J * 3, pos + (p.range.first + t * k) * J * 3, sizeof(float) * J * 3);
      float* out = set.targets_3d.data() + offset * J * 3;
      world_to_camera(*p.camera, world.data(), out, static_cast<size_t>(T * J));
      float* root = set.root_3d.data() + offset * 3;
      for (int64_t t = 0; t < T; ++t) {
        float* pose = out + t * J * 3;
        std::copy(pose, pose + 3, root + t * 3);
        for (int j = 1; j < J; ++j)
          for (int d = 0; d < 3; ++d) pose[j * 3 + d] -= root[t * 3 + d];
        std::fill(pose, pose + 3, 0.0f);
      }
    }
    offset += T;
  }
  return set;
}

void check_sequence_values(const SequenceSet& set, const std::string& source, const char* role) {
  constexpr float kLimit = kMaxAbsValue;
  const int64_t joints = set.num_joints;
  auto check = [&](const std::vector<float>& values, int dims, const char* what) {
    if (values.empty()) return;
    for (const auto& seq : set.sequences) {
      const int64_t begin = seq.offset * joints * dims, end = (seq.offset + seq.frames) * joints * dims;
      for (int64_t i = begin; i < end; ++i) {
        const float v = values[static_cast<size_t>(i)];
        if (std::isfinite(v) && std::fabs(v) <= kLimit) continue;
        const int64_t frame = (i - begin) / (joints * dims), joint = (i - begin) / dims % joints;
        throw Error(fmt::format("{}: {} data, subject {} action '{}' camera {}: {} of frame {} (after "
                                "downsample/subset) joint {} is {}; every value must be finite and within "
                                "+-{:g}",
                                source, role, seq.subject, seq.action, seq.camera, what, frame, joint, v,
                                kLimit));
      }
    }
  };
  check(set.inputs_2d, 2, "a 2D keypoint (normalised)");
  check(set.targets_3d, 3, "a 3D position (metres)");
}

}  // namespace liftkit::data
