// The synthetic Human3.6M-format generator: for each subject a body, for each action a
// motion program walked along a floor path frame by frame, then each real camera's 2D
// projection with optional detector-like noise. Every random draw comes from a stream
// named by (seed, subject, action[, camera]), so results do not depend on what else is
// generated.
#include "data/synth.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "data/camera.h"
#include "core/numbers.h"
#include "core/error.h"
#include "data/h36m.h"
#include "data/synth_motion.h"

namespace liftkit::data {
namespace {

using synth::Gait;
using synth::PathKind;
using synth::Rng;

constexpr int kJoints = 17;

// A closed curve on the floor, x/y in metres, inside the region all four Human3.6M
// cameras see (roughly |x| < 1.5, -1 < y < 1.5; its middle is near (0, 0.25)).
struct FloorPath {
  PathKind kind = PathKind::kWander;
  double cx = 0, cy = 0, rx = 1, ry = 1, rot = 0;
  double dir = 1;  // +1 anticlockwise, -1 clockwise

  void at(double theta, double& x, double& y) const {
    double u, v;
    if (kind == PathKind::kFigureEight) {
      u = rx * std::sin(theta);
      v = ry * std::sin(2 * theta);
    } else {
      const double wobble = kind == PathKind::kWobblyLoop ? 1 + 0.12 * std::sin(3 * theta) : 1;
      u = wobble * rx * std::cos(theta);
      v = wobble * ry * std::sin(theta);
    }
    x = cx + std::cos(rot) * u - std::sin(rot) * v;
    y = cy + std::sin(rot) * u + std::cos(rot) * v;
  }
  // Direction of travel (radians) and metres per radian of theta at theta.
  void tangent(double theta, double& heading, double& metres_per_rad) const {
    const double h = 1e-4;
    double x0, y0, x1, y1;
    at(theta - h, x0, y0);
    at(theta + h, x1, y1);
    heading = std::atan2(dir * (y1 - y0), dir * (x1 - x0));
    metres_per_rad = std::hypot(x1 - x0, y1 - y0) / (2 * h);
  }
};

FloorPath make_path(PathKind kind, Rng& rng) {
  FloorPath p;
  p.kind = kind;
  p.cx = rng.uniform(-0.15, 0.15);
  p.cy = 0.25 + rng.uniform(-0.1, 0.1);
  p.rot = rng.uniform(-0.25, 0.25);
  p.dir = rng.uniform() < 0.5 ? 1.0 : -1.0;
  switch (kind) {
    case PathKind::kWander:
      p.rx = rng.uniform(0.4, 0.8);
      p.ry = rng.uniform(0.3, 0.6);
      break;
    case PathKind::kLoop:
      p.rx = rng.uniform(0.95, 1.2);
      p.ry = rng.uniform(0.65, 0.85);
      break;
    case PathKind::kFigureEight:
      p.rx = rng.uniform(0.95, 1.15);
      p.ry = rng.uniform(0.6, 0.8);
      break;
    case PathKind::kWobblyLoop:
      p.rx = rng.uniform(0.95, 1.2);
      p.ry = rng.uniform(0.6, 0.8);
      break;
  }
  return p;
}

double wrap(double a) { return std::remainder(a, 2 * kPi); }

// World positions [frames, 17, 3] of one action: integrates travel along the path and the
// gait phase, turns the body (following the path while walking, drifting while still),
// keeps the feet planted when standing and the lowest ankle at ankle height.
void simulate(const synth::Body& body, const std::string& type, Rng& rng, int64_t frames,
              double fps, float* out) {
  const double dt = 1.0 / fps;
  const auto motion = synth::make_motion(body, type, rng, double(frames) * dt);
  const FloorPath path = make_path(motion->path(), rng);
  double theta = rng.uniform(0, 2 * kPi);
  double heading = rng.uniform(-kPi, kPi);
  const double leg_m = body.thigh_m + body.shin_m;
  Gait gait;
  gait.phase = rng.uniform(0, 2 * kPi);
  std::array<synth::Vec3, kJoints> joints;

  for (int64_t f = 0; f < frames; ++f) {
    const double t = double(f) * dt;
    gait.speed_mps = motion->speed_mps(t);
    gait.amount = std::clamp(gait.speed_mps / 0.5, 0.0, 1.0);
    const bool travelling = gait.amount > 0.3;

    double along, metres_per_rad, x, y;
    path.tangent(theta, along, metres_per_rad);
    path.at(theta, x, y);
    if (f == 0 && travelling) heading = along;
    if (f > 0 && travelling) {
      const double max_turn = 4.0 * dt;  // rad per frame; enough for the tightest bends
      heading += std::clamp(wrap(along - heading), -max_turn, max_turn);
    } else if (f > 0) {
      heading += motion->turn_rad(t) - motion->turn_rad(t - dt);
    }

    synth::forward_kinematics(body, motion->pose(t, gait), heading, joints);
    const synth::Vec3& lf = joints[6];
    const synth::Vec3& rf = joints[3];
    const double plant = 1.0 - gait.amount;  // standing: feet stay where they are
    const synth::Vec3 root{x - plant * 0.5 * (lf.x + rf.x), y - plant * 0.5 * (lf.y + rf.y),
                           body.ankle_height_m - std::min(lf.z, rf.z)};
    float* o = out + f * kJoints * 3;
    for (int j = 0; j < kJoints; ++j) {
      o[3 * j] = float(root.x + joints[j].x);
      o[3 * j + 1] = float(root.y + joints[j].y);
      o[3 * j + 2] = float(root.z + joints[j].z);
    }

    theta += path.dir * gait.speed_mps * dt / std::max(metres_per_rad, 1e-3);
    gait.phase += 2 * kPi * gait.speed_mps / synth::stride_m(leg_m, gait.speed_mps) * dt;
  }
}

// keypoints [T, J, 2] pixels (in place) and confidence [T, J]: Gaussian jitter of
// noise_px per coordinate, and 1% outliers thrown 20-60 px with low confidence.
void add_detector_noise(float* keypoints, float* confidence, int64_t n, double noise_px, Rng& rng) {
  for (int64_t i = 0; i < n; ++i) {
    double ex = noise_px * rng.normal(), ey = noise_px * rng.normal();
    double conf;
    if (rng.uniform() < 0.01) {
      const double r = rng.uniform(20, 60), a = rng.uniform(0, 2 * kPi);
      ex += r * std::cos(a);
      ey += r * std::sin(a);
      conf = rng.uniform(0.05, 0.5);
    } else {
      conf = 0.9 + 0.099 * std::exp(-(ex * ex + ey * ey) / (4 * noise_px * noise_px));
    }
    keypoints[2 * i] += float(ex);
    keypoints[2 * i + 1] += float(ey);
    confidence[i] = float(conf);
  }
}

Action make_action(const synth::Body& body, const std::string& subject, const std::string& type,
                   const std::string& name, const std::vector<Camera>& cameras,
                   const SynthOptions& o) {
  const int64_t frames = o.frames;
  const size_t n = size_t(frames) * kJoints;
  Action a;
  a.positions_3d = FloatArray({frames, kJoints, 3});
  Rng motion_rng(synth::stream_seed(o.seed, {"motion", subject, name}));
  simulate(body, type, motion_rng, frames, o.fps, a.positions_3d->data());

  const int64_t c = int64_t(cameras.size());
  a.keypoints_2d = FloatArray({c, frames, kJoints, 2});
  if (o.noise_px > 0) a.confidence_2d = FloatArray({c, frames, kJoints});
  std::vector<float> in_camera(n * 3);
  for (int64_t i = 0; i < c; ++i) {
    const Camera& cam = cameras[size_t(i)];
    a.cameras.push_back(cam.id);
    float* kp = a.keypoints_2d.data() + size_t(i) * n * 2;
    world_to_camera(cam, a.positions_3d->data(), in_camera.data(), n);
    project_to_pixels(cam, in_camera.data(), kp, n);
    if (o.noise_px > 0) {
      Rng noise_rng(synth::stream_seed(o.seed, {"noise", subject, name, cam.id}));
      add_detector_noise(kp, a.confidence_2d->data() + size_t(i) * n, int64_t(n), o.noise_px,
                         noise_rng);
    }
  }
  return a;
}

void check_options(const SynthOptions& o) {
  if (o.frames < 1)
    throw Error("synthetic data: frames must be at least 1, got " + std::to_string(o.frames));
  if (!(o.fps > 0) || !std::isfinite(o.fps))
    throw Error("synthetic data: fps must be a positive number, got " + std::to_string(o.fps));
  if (!(o.noise_px >= 0) || !std::isfinite(o.noise_px))
    throw Error("synthetic data: noise_px must be >= 0, got " + std::to_string(o.noise_px));
  const auto known = h36m_subjects();
  const std::set<std::string> valid(known.begin(), known.end());
  for (const auto& s : o.subjects) {
    if (valid.count(s)) continue;
    std::ostringstream os;
    os << "synthetic data: unknown subject '" << s << "'; valid subjects:";
    for (const auto& k : known) os << " " << k;
    throw Error(os.str());
  }
  // Refused before anything is allocated (a bare std::bad_alloc names nothing).
  const std::set<std::string> distinct(o.subjects.begin(), o.subjects.end());
  const int64_t subjects = o.subjects.empty() ? int64_t(known.size()) : int64_t(distinct.size());
  const int64_t actions = subjects * 2 * int64_t(h36m_action_types().size());
  const int64_t cameras = 4;
  // float32 per frame of one action: 3D, 2D of every camera, confidences when noisy.
  const int64_t bytes_per_frame =
      4 * (kJoints * 3 + cameras * kJoints * 2 + (o.noise_px > 0 ? cameras * kJoints : 0));
  const int64_t max_frames = kMaxSynthBytes / (bytes_per_frame * std::max<int64_t>(actions, 1));
  if (o.frames > max_frames)
    throw UsageError(fmt::format(
        "synthetic data: frames {} is too large: {} subject(s) x {} actions at {} bytes per "
        "frame allow at most {} frames per action (the limit is {} GiB of data in all)",
        o.frames, subjects, actions / std::max<int64_t>(subjects, 1), bytes_per_frame, max_frames,
        kMaxSynthBytes >> 30));
}

}  // namespace

Dataset synthesize(const SynthOptions& options) {
  check_options(options);
  Dataset d;
  d.layout = "h36m17";
  d.fps = options.fps;
  d.skeleton = h36m17_skeleton();
  const auto subjects = options.subjects.empty() ? h36m_subjects() : options.subjects;
  for (const auto& name : subjects) {
    if (d.subjects.count(name)) continue;  // listed twice
    Subject& subject = d.subjects[name];
    const std::vector<Camera> cameras = h36m_cameras(name);
    for (const Camera& cam : cameras) subject.cameras[cam.id] = cam;
    Rng body_rng(synth::stream_seed(options.seed, {"body", name}));
    const synth::Body body = synth::make_body(body_rng);
    for (const auto& type : h36m_action_types()) {
      for (const char* take : {"1", "2"}) {
        const std::string action = type + " " + take;
        subject.actions[action] = make_action(body, name, type, action, cameras, options);
      }
    }
  }
  return d;
}

}  // namespace liftkit::data
