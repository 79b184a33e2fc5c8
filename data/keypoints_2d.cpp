#include "data/keypoints_2d.h"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <cctype>
#include <map>
#include <optional>
#include <sstream>

#include "core/error.h"
#include "data/hdf5_handles.h"
#include "data/text.h"

namespace liftkit::data {
namespace {

constexpr int kJoints = 17;
// Largest |value| read as a keypoint coordinate or score (a 100-megapixel image is 12,000 wide).
constexpr double kMaxKeypointValue = 1e7;

// COCO-17: 0 nose, 1/2 left/right eye, 3/4 left/right ear, 5/6 shoulders, 7/8 elbows,
// 9/10 wrists, 11/12 hips, 13/14 knees, 15/16 ankles (left first).
enum Coco { kNose = 0, kLEye, kREye, kLEar, kREar, kLShoulder, kRShoulder, kLElbow, kRElbow,
            kLWrist, kRWrist, kLHip, kRHip, kLKnee, kRKnee, kLAnkle, kRAnkle };

struct Point {
  float x, y, score;
};

Point coco(const float* k, int i) { return {k[3 * i], k[3 * i + 1], k[3 * i + 2]}; }
Point mid(Point a, Point b) { return {(a.x + b.x) / 2, (a.y + b.y) / 2, std::min(a.score, b.score)}; }

// The number in an AlphaPose image_id: "000123.jpg" -> 123, "frame_17.png" -> 17.
std::optional<int64_t> frame_number(const std::string& image_id) {
  std::string stem = image_id.substr(0, image_id.find_last_of('.'));
  const size_t end = stem.find_last_of("0123456789");
  if (end == std::string::npos) return std::nullopt;
  size_t begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
  if (end - begin > 15) return std::nullopt;
  return std::stoll(stem.substr(begin, end - begin + 1));
}

}  // namespace

std::vector<float> coco_to_h36m(const float* k) {
  const Point pelvis = mid(coco(k, kLHip), coco(k, kRHip));
  const Point thorax = mid(coco(k, kLShoulder), coco(k, kRShoulder));
  const Point nose = coco(k, kNose);
  const Point eyes = mid(coco(k, kLEye), coco(k, kREye));
  const Point ears = mid(coco(k, kLEar), coco(k, kREar));
  // Human3.6M's Head is the top of the head: above the ears' midpoint by the nose-to-eyes
  // rise, i.e. ears + (eyes - nose).
  const Point head{ears.x + (eyes.x - nose.x), ears.y + (eyes.y - nose.y),
                   std::min({ears.score, eyes.score, nose.score})};
  const Point h36m[kJoints] = {
      pelvis,                       // 0 Hip
      coco(k, kRHip),               // 1 RHip
      coco(k, kRKnee),              // 2 RKnee
      coco(k, kRAnkle),             // 3 RFoot
      coco(k, kLHip),               // 4 LHip
      coco(k, kLKnee),              // 5 LKnee
      coco(k, kLAnkle),             // 6 LFoot
      mid(pelvis, thorax),          // 7 Spine
      thorax,                       // 8 Thorax
      nose,                         // 9 Neck/Nose
      head,                         // 10 Head
      coco(k, kLShoulder),          // 11 LShoulder
      coco(k, kLElbow),             // 12 LElbow
      coco(k, kLWrist),             // 13 LWrist
      coco(k, kRShoulder),          // 14 RShoulder
      coco(k, kRElbow),             // 15 RElbow
      coco(k, kRWrist),             // 16 RWrist
  };
  std::vector<float> out;
  for (const Point& p : h36m) out.insert(out.end(), {p.x, p.y, p.score});
  return out;
}

int64_t fill_gaps(FloatArray& xy, const std::vector<uint8_t>& observed, const std::string& source) {
  const int64_t T = xy.dim(0), J = xy.dim(1);
  LIFTKIT_ASSERT(static_cast<int64_t>(observed.size()) == T * J, "fill_gaps: one flag per joint value");
  int64_t filled = 0;
  for (int64_t j = 0; j < J; ++j) {
    std::vector<int64_t> seen;
    for (int64_t t = 0; t < T; ++t)
      if (observed[static_cast<size_t>(t * J + j)]) seen.push_back(t);
    if (seen.empty())
      throw Error(fmt::format("{}: joint {} is never detected with enough confidence in {} frames", source, j, T));
    auto at = [&](int64_t t, int d) -> float& { return xy.values[static_cast<size_t>((t * J + j) * 2 + d)]; };
    size_t next = 0;  // index into seen of the first observed frame >= t
    for (int64_t t = 0; t < T; ++t) {
      while (next < seen.size() && seen[next] < t) ++next;
      if (next < seen.size() && seen[next] == t) continue;
      ++filled;
      const int64_t after = next < seen.size() ? seen[next] : -1, before = next > 0 ? seen[next - 1] : -1;
      for (int d = 0; d < 2; ++d) {
        if (before < 0) at(t, d) = at(after, d);
        else if (after < 0) at(t, d) = at(before, d);
        else {
          const float w = static_cast<float>(t - before) / static_cast<float>(after - before);
          at(t, d) = (1 - w) * at(before, d) + w * at(after, d);
        }
      }
    }
  }
  return filled;
}

namespace {

// "a string (\"high\")", "a list", "null", "1.5": what a JSON value is, for messages.
std::string type_of(const nlohmann::json& v) {
  if (v.is_string()) {
    const std::string s = v.get<std::string>();
    return fmt::format("a string (\"{}\")", escaped(s.size() > 20 ? s.substr(0, 20) + "..." : s));
  }
  if (v.is_array()) return "a list";
  if (v.is_object()) return "an object";
  if (v.is_null()) return "null";
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  return v.dump();
}

}  // namespace

namespace {

// Detections -> the followed person's best detection per frame: frame -> (score, H36M
// keypoints).
using BestPerFrame = std::map<int64_t, std::pair<double, std::vector<float>>>;

// One detection (index i of the list) into `best`.
void take_detection(const nlohmann::json& d, size_t i, const std::string& path, const AlphaPoseOptions& options,
                    BestPerFrame& best) {
  auto bad = [&](const std::string& what) { return Error(fmt::format("{}: detection {}: {}", path, i, what)); };
  if (!d.is_object()) throw bad("expected an object {image_id, keypoints, score}");
  if (!d.contains("image_id") || !d["image_id"].is_string()) throw bad("expected a string 'image_id'");
  const auto frame = frame_number(d["image_id"].get<std::string>());
  if (!frame) throw bad(fmt::format("image_id \"{}\" holds no frame number", d["image_id"].get<std::string>()));
  if (!d.contains("keypoints") || !d["keypoints"].is_array() || d["keypoints"].size() != 3 * kJoints)
    throw bad("expected 'keypoints' with 51 numbers (x, y, score for COCO's 17 keypoints)");
  std::vector<float> k;
  for (const auto& v : d["keypoints"]) {
    if (!v.is_number() || !std::isfinite(v.get<double>())) throw bad("'keypoints' holds a value that is not a finite number");
    // Converted to float only when it fits (a larger double is undefined behaviour as a
    // float); far outside any image, x and y would overflow in the joint midpoints.
    const double x = v.get<double>();
    if (std::abs(x) > kMaxKeypointValue)
      throw bad(fmt::format("'keypoints' holds {}; expected pixel coordinates and scores within +-{:g}", x,
                            kMaxKeypointValue));
    k.push_back(static_cast<float>(x));
  }
  if (d.contains("score") && (!d["score"].is_number() || !std::isfinite(d["score"].get<double>())))
    throw bad(fmt::format("'score' is {}; expected a finite number (the detection's confidence)", type_of(d["score"])));
  const double score = d.contains("score") ? d["score"].get<double>() : 0.0;
  if (options.person >= 0) {
    if (!d.contains("idx")) throw bad("--person needs AlphaPose's tracking ids ('idx'); this detection has none");
    // AlphaPose writes idx as a number, or as a list of one number. A list of several ids
    // names several tracks, and --person could not say which detection is whose.
    const nlohmann::json& idx = d["idx"].is_array() && d["idx"].size() == 1 ? d["idx"][0] : d["idx"];
    // Compared as numbers: get<int64_t>() of 1.5 would be 1, and of 1e30 undefined.
    if (!idx.is_number() || !std::isfinite(idx.get<double>()) || std::floor(idx.get<double>()) != idx.get<double>())
      throw bad(fmt::format("'idx' is {}; expected one tracking id (an integer, or a list of one)",
                            idx.is_array() ? fmt::format("a list of {} values", idx.size()) : type_of(idx)));
    if (idx.get<double>() != static_cast<double>(options.person)) return;
  }
  auto it = best.find(*frame);
  if (it == best.end() || score > it->second.first) best[*frame] = {score, coco_to_h36m(k.data())};
}

// Parses `input` (a string or a stream) one detection at a time: each element of the
// top-level list is taken and discarded as soon as it is complete, so memory holds one
// detection and the per-frame result, not the document (a 368 MB file of 10^6 detections
// used to peak at 2.1 GB).
Keypoints2D keypoints_from(const BestPerFrame& best, const std::string& path, const AlphaPoseOptions& options);

template <typename Input>
Keypoints2D parse_stream(Input&& input, const std::string& path, const AlphaPoseOptions& options) {
  using Event = nlohmann::json::parse_event_t;
  BestPerFrame best;
  size_t index = 0;
  bool list = false;
  const auto callback = [&](int depth, Event event, nlohmann::json& parsed) -> bool {
    if (depth == 0 && (event == Event::array_start)) list = true;
    if (depth == 0 && event == Event::object_start)
      throw Error(path + ": expected AlphaPose's results JSON, a list of detections [{image_id, keypoints, score}, ...]");
    if (!list || depth != 1) return true;
    if (event == Event::object_end || event == Event::array_end || event == Event::value) {
      take_detection(parsed, index++, path, options, best);
      return false;  // discard it: the list stays empty
    }
    return true;
  };
  try {
    const nlohmann::json doc = nlohmann::json::parse(std::forward<Input>(input), callback);
    if (!doc.is_array())
      throw Error(path + ": expected AlphaPose's results JSON, a list of detections [{image_id, keypoints, score}, ...]");
  } catch (const nlohmann::json::parse_error& e) {
    throw Error(fmt::format("{}: not valid JSON (byte {}): {}", path, e.byte, json_error_text(e.what())));
  } catch (const nlohmann::json::exception& e) {
    // A number beyond double's range (1e999) is an out_of_range error, not a parse_error.
    throw Error(fmt::format("{}: not valid JSON: {}", path, json_error_text(e.what())));
  }
  return keypoints_from(best, path, options);
}

}  // namespace

Keypoints2D read_alphapose(const std::string& path, const AlphaPoseOptions& options) {
  h5::require_regular_file(path, "an AlphaPose results file (JSON)");  // a FIFO would block
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open the AlphaPose results file");
  Keypoints2D out = parse_stream(in, path, options);
  if (in.bad()) throw Error(path + ": cannot read the AlphaPose results file");
  return out;
}

Keypoints2D parse_alphapose(const std::string& text, const std::string& path,
                            const AlphaPoseOptions& options) {
  return parse_stream(text, path, options);
}

namespace {

Keypoints2D keypoints_from(const BestPerFrame& best, const std::string& path, const AlphaPoseOptions& options) {
  if (best.empty())
    throw Error(options.person >= 0 ? fmt::format("{}: no detection of person {} (idx)", path, options.person)
                                    : fmt::format("{}: no detections", path));

  Keypoints2D out;
  out.person = options.person;
  out.first_frame = best.begin()->first;
  const int64_t T = best.rbegin()->first - out.first_frame + 1;
  if (T > kMaxAlphaPoseFrames)
    throw Error(fmt::format("{}: detections span frames {} to {} ({} frames); at most {} frames are read (gaps "
                            "between detections are filled)",
                            path, out.first_frame, best.rbegin()->first, T, kMaxAlphaPoseFrames));
  out.pixels = FloatArray({T, kJoints, 2});
  std::vector<uint8_t> observed(static_cast<size_t>(T * kJoints), 0);
  out.frames_missing = T - static_cast<int64_t>(best.size());
  for (const auto& [frame, entry] : best) {
    const int64_t t = frame - out.first_frame;
    for (int j = 0; j < kJoints; ++j) {
      const float* p = &entry.second[static_cast<size_t>(3 * j)];
      out.pixels.values[static_cast<size_t>((t * kJoints + j) * 2)] = p[0];
      out.pixels.values[static_cast<size_t>((t * kJoints + j) * 2 + 1)] = p[1];
      observed[static_cast<size_t>(t * kJoints + j)] = p[2] >= options.min_confidence;
    }
  }
  out.joints_filled = fill_gaps(out.pixels, observed, path);
  return out;
}

}  // namespace

}  // namespace liftkit::data
