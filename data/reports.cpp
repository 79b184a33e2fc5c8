// Human-readable and JSON reports about datasets and cameras (see reports.h).
#include "data/reports.h"

#include <fmt/format.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "core/error.h"
#include "data/h36m.h"

namespace liftkit::data {
namespace {

// ---- JSON for `data cameras --json` ----

// Keys in the order written, and float numbers: each camera figure prints as the shortest
// text that reads back as the same float ("1145.0499", not its double "1145.0498046875").
using CameraJson = nlohmann::basic_json<nlohmann::ordered_map, std::vector, std::string, bool,
                                        std::int64_t, std::uint64_t, float>;

template <size_t N>
CameraJson json_floats(const std::array<float, N>& values) {
  for (const float v : values)
    LIFTKIT_ASSERT(std::isfinite(v), "camera parameters must be finite for JSON");
  return CameraJson(values);
}

CameraJson camera_json(const Camera& cam) {
  CameraJson j;
  j["id"] = cam.id;
  j["res_w"] = cam.res_w;
  j["res_h"] = cam.res_h;
  j["focal_length"] = json_floats(cam.focal_length);
  j["center"] = json_floats(cam.center);
  j["radial_distortion"] = json_floats(cam.radial_distortion);
  j["tangential_distortion"] = json_floats(cam.tangential_distortion);
  j["orientation"] = json_floats(cam.orientation);
  j["translation"] = json_floats(cam.translation);
  return j;
}

template <size_t N>
std::string text_floats(const std::array<float, N>& values) {
  std::string out = "(";
  for (size_t i = 0; i < N; ++i) out += fmt::format("{}{:g}", i ? ", " : "", values[i]);
  return out + ")";
}

}  // namespace

// "7 subjects, 210 actions, 4 cameras per subject, 126000 frames".
// Frames count each action once (per camera they are the same), the 2D length.
std::string dataset_counts(const Dataset& dataset) {
  size_t actions = 0, max_cameras = 0;
  int64_t frames = 0;
  for (const auto& [name, subject] : dataset.subjects) {
    actions += subject.actions.size();
    max_cameras = std::max(max_cameras, subject.cameras.size());
    for (const auto& [action_name, action] : subject.actions) frames += action.num_frames();
  }
  return fmt::format("{} subjects, {} actions, {} cameras per subject, {} frames",
                     dataset.subjects.size(), actions, max_cameras, frames);
}

void write_cameras(const std::vector<std::string>& subjects, bool json, std::ostream& out) {
  if (json) {
    CameraJson all = CameraJson::object();
    for (const auto& subject : subjects) {
      CameraJson cameras = CameraJson::array();
      for (const auto& cam : h36m_cameras(subject)) cameras.push_back(camera_json(cam));
      all[subject] = std::move(cameras);
    }
    out << all.dump(2) << "\n";
    return;
  }
  for (const auto& subject : subjects) {
    out << subject << "\n";
    for (const auto& cam : h36m_cameras(subject)) {
      out << fmt::format(
          "  {}  {}x{} px  focal_length {}  center {}  radial {}  tangential {}\n"
          "            orientation (w,x,y,z) {}  translation_m {}\n",
          cam.id, cam.res_w, cam.res_h, text_floats(cam.focal_length), text_floats(cam.center),
          text_floats(cam.radial_distortion), text_floats(cam.tangential_distortion),
          text_floats(cam.orientation), text_floats(cam.translation));
    }
  }
}


}  // namespace liftkit::data
