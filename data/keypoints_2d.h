// 2D keypoints of one video for `liftkit infer`: AlphaPose's results JSON (COCO-17 per
// detection) mapped to Human3.6M's 17 joints, one person per frame, gaps filled over time.
// Torch-free. The joint mapping is documented in docs/bvh.md ("From a video").
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/array.h"

namespace liftkit::data {

struct Keypoints2D {
  FloatArray pixels;          // [T, 17, 2] Human3.6M order, pixels; gaps filled
  int64_t first_frame = 0;    // frame number of row 0 (from AlphaPose's image_id)
  int64_t frames_missing = 0; // frames with no detection of the person (filled)
  int64_t joints_filled = 0;  // joint values filled (missing frames' joints included)
  int person = -1;            // AlphaPose's tracked idx used, -1 when untracked
};

struct AlphaPoseOptions {
  int person = -1;               // tracked idx to follow; -1: the highest-scoring detection per frame
  double min_confidence = 0.3;   // keypoints below this score are filled from neighbouring frames
};

// COCO-17 keypoints [17 x (x, y, score)] -> Human3.6M-17 [17 x (x, y, score)]; derived
// joints take the lowest score of their sources.
std::vector<float> coco_to_h36m(const float* coco_xys);

// Reads AlphaPose's results JSON: a list of {image_id, keypoints [51], score, idx?}. Frame
// numbers are the number in image_id ("000123.jpg" -> 123). Throws liftkit::Error naming the
// file (and the entry) when it is not such a file, has no detection of the person, or a
// joint is never seen with enough confidence.
Keypoints2D read_alphapose(const std::string& path, const AlphaPoseOptions& options);
// read_alphapose on the file's text; `source` names it in errors. The frames from the first
// to the last detection may span at most kMaxAlphaPoseFrames (gaps are filled, so the span
// is what gets allocated).
inline constexpr int64_t kMaxAlphaPoseFrames = 1'000'000;  // 5.5 hours at 50 fps
Keypoints2D parse_alphapose(const std::string& text, const std::string& source,
                            const AlphaPoseOptions& options);

// Fills values whose `observed` flag is 0 by linear interpolation over time between the
// nearest observed frames of the same joint (held constant before the first / after the
// last). xy: [T, J, 2], observed: T*J flags. Returns the number of filled joint values;
// throws liftkit::Error (naming `source`) when a joint is never observed.
int64_t fill_gaps(FloatArray& xy, const std::vector<uint8_t>& observed, const std::string& source);

}  // namespace liftkit::data
