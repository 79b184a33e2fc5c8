// Procedural, Human3.6M-format training data: real cameras, per-subject bone lengths,
// per-action motion, projected 2D with optional detector-like noise.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

struct SynthOptions {
  std::vector<std::string> subjects;  // empty: all 7 Human3.6M subjects
  int64_t frames = 600;               // frames per action sequence
  uint64_t seed = 1;
  double noise_px = 0.0;              // std of 2D pixel jitter; > 0 also adds rare outliers
  double fps = 50.0;
};

// The most data synthesize() makes in one call, all arrays together: 8 GiB is ~1.3 M
// frames per action for one subject, ~190,000 for all seven (Human3.6M's longest take
// has ~6,300). Writing a file needs about twice as much again, briefly.
inline constexpr int64_t kMaxSynthBytes = int64_t{8} << 30;

// Deterministic for given options: the same options give bit-identical datasets.
//
// What comes out:
// - layout "h36m17", h36m17_skeleton(), the given fps; per subject its 4 published
//   cameras (h36m_cameras) and 30 actions, "<Type> 1" and "<Type> 2" for each of
//   h36m_action_types() (real Human3.6M spells some second takes differently).
// - positions_3d [T, 17, 3]: world metres, z up, feet on the floor (the lower ankle at
//   ~8 cm), within ~2 m of the capture centre (0, 0.25) so every joint is in front of and
//   almost always inside every camera's image. Bone lengths are fixed per subject (height
//   1.60-1.85 m); each action type has its own motion (walking gaits, sitting, gestures).
// - keypoints_2d [4, T, 17, 2]: project_to_pixels(world_to_camera(positions_3d)), plus,
//   when noise_px > 0, Gaussian jitter of noise_px per coordinate and ~1% outliers moved
//   20-60 px.
// - confidence_2d [4, T, 17]: only when noise_px > 0 (absent for clean data): 0.9-1.0
//   for jittered joints (higher the smaller the jitter), 0.05-0.5 for outliers.
// Every random draw comes from a stream named by (seed, subject, action[, camera]), so a
// subject's data does not depend on which other subjects are generated, and noise_px
// changes the 2D only. Throws liftkit::Error for an unknown subject (listing the valid
// ones), frames < 1, fps <= 0 or noise_px < 0, and liftkit::UsageError for frames that
// would make more than kMaxSynthBytes (the message gives the largest allowed).
Dataset synthesize(const SynthOptions& options);

}  // namespace liftkit::data
