// The result of an evaluation: error sums per action group, the published-table view of
// them and their JSON form. Torch-free, so reports can be built and printed anywhere.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace liftkit::eval {

// Error sums of one action group ("Walking" gathers "Walking", "Walking 1", ... over all
// cameras), so that groups are frame-weighted: mean = sum / frames.
struct GroupSums {
  int64_t frames = 0;           // evaluated output frames
  int64_t velocity_frames = 0;  // frame-to-frame differences: frames - 1 per sequence
  double mpjpe_mm = 0.0;        // sums over frames of the per-frame errors, millimetres
  double p_mpjpe_mm = 0.0;
  double n_mpjpe_mm = 0.0;
  double mpjve_mm = 0.0;        // sum over velocity_frames
  // With a trajectory model: frames scored, the root position error's sum, and the sum of
  // the absolute (camera-frame) MPJPE of pose + trajectory against the true positions.
  int64_t root_frames = 0;
  double root_mm = 0.0;
  double absolute_mm = 0.0;

  GroupSums& operator+=(const GroupSums& o) {
    frames += o.frames;
    velocity_frames += o.velocity_frames;
    mpjpe_mm += o.mpjpe_mm;
    p_mpjpe_mm += o.p_mpjpe_mm;
    n_mpjpe_mm += o.n_mpjpe_mm;
    mpjve_mm += o.mpjve_mm;
    root_frames += o.root_frames;
    root_mm += o.root_mm;
    absolute_mm += o.absolute_mm;
    return *this;
  }
};

// Mean errors in millimetres; NaN where not computed (full_metrics off, or no velocities).
struct Errors {
  double mpjpe_mm = 0.0;
  double p_mpjpe_mm = 0.0;
  double n_mpjpe_mm = 0.0;
  double mpjve_mm = 0.0;
  double root_mm = 0.0;      // mean root position error (trajectory); NaN without a trajectory model
  double absolute_mm = 0.0;  // absolute MPJPE of pose + trajectory in the camera frame; NaN without
};

// One evaluated sequence (one camera of one action of one subject) and its error sums: what
// a paired bootstrap over test sequences resamples (experiments/stats.h).
struct SequenceSums {
  std::string subject, action, camera;
  GroupSums sums;
};

// The frame-weighted means of `sums` by the report's rules: NaN where not computed
// (full_metrics off, no frames, no velocities, no trajectory).
Errors means(const GroupSums& sums, bool full_metrics);

struct EvalReport {
  std::string model_name;        // family and receptive field, e.g. "videopose3d-27f"
  int64_t parameters = 0;
  int64_t receptive_field = 0;   // frames
  bool tta = true;               // test-time flip augmentation
  bool full_metrics = true;      // false: only MPJPE was computed
  bool trajectory = false;       // a trajectory model was evaluated too (root and absolute errors)
  std::map<std::string, GroupSums> groups;  // by action group
  std::vector<SequenceSums> sequences;      // in evaluation order; their sums add up to `groups`

  // Human3.6M's 15 groups in the order papers tabulate them (those present), then any
  // other groups by name.
  std::vector<std::string> group_order() const;
  // Frame-weighted means of one group; throws liftkit::Error for an unknown group.
  Errors group_errors(const std::string& group) const;
  // The headline "Avg": the unweighted mean of the groups' means (NaN with no groups).
  Errors average() const;
  // Mean over every evaluated frame, all groups pooled (what training logs as validation).
  Errors frame_weighted() const;
  int64_t total_frames() const;
};

// Model name as reports print it: "<family>-<receptive field>f".
std::string model_name(const std::string& family, int64_t receptive_field);

// The table researchers publish: a header line (model, parameters, receptive field, TTA,
// frames), then one column per group with its short name ("Dir.", ..., "WalkT.", other
// groups by name, "Avg") and one row per protocol (MPJPE, P-MPJPE, N-MPJPE, MPJVE; only
// MPJPE when full_metrics is off; with a trajectory model also "Root", the mean root
// position error, and "Abs-MPJPE", pose + trajectory against the camera-frame joints), errors in mm to one decimal; columns aligned by display
// width, so multi-byte names line up.
std::string format_table(const EvalReport& report);

// One line per computed metric that is NaN or infinite ("MPJPE of action group 'Walking'
// is nan"), in table order; empty when every computed value is finite. Values not
// computed (full_metrics off, no velocities) are not listed. The table shows such values
// as "nan", "inf" or "-inf"; "-" marks only values not computed.
std::vector<std::string> non_finite_metrics(const EvalReport& report);

// {"model": ..., "parameters": N, "receptive_field": R, "tta": bool,
//  "actions": {"<group>": {"frames": n, "mpjpe": mm, "p_mpjpe": mm, "n_mpjpe": mm,
//  "mpjve": mm}}, "average": {"mpjpe": ..., "p_mpjpe": ..., "n_mpjpe": ..., "mpjve": ...}};
// with a trajectory model each also has "root" and "abs_mpjpe" (mm) after "mpjve"; then
// "sequences": [{"subject", "action", "camera", "frames", "mpjpe", ...}], each sequence's
// means in evaluation order.
// Groups in group_order(); values not computed are null; keys in the order shown, indented
// by two spaces per level. Ends with a newline.
std::string to_json(const EvalReport& report);

// Writes to_json(report) to "<path>.tmp-<pid>", then renames it over `path`; throws
// liftkit::Error naming the path on failure, leaving nothing behind.
void write_json(const EvalReport& report, const std::string& path);

// A JSON string literal, quotes included, with quotes, backslashes and control characters
// escaped (UTF-8 passes through; bytes that are not UTF-8 become U+FFFD).
std::string json_string(const std::string& text);

}  // namespace liftkit::eval
