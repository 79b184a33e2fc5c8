// Building blocks of the synthetic action programs (synth_actions.cpp): smooth random
// signals, schedules of sub-activities, standing, weight shifts, seating, walking, and
// hand targets near the body. Internal to the data library.
#pragma once

#include <algorithm>
#include <array>
#include <type_traits>
#include <vector>

#include "core/numbers.h"
#include "data/synth_motion.h"

namespace liftkit::data::synth {

inline double mix(double a, double b, double w) { return a + w * (b - a); }
inline Vec3 mix(Vec3 a, Vec3 b, double w) {
  return {mix(a.x, b.x, w), mix(a.y, b.y, w), mix(a.z, b.z, w)};
}
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// A smooth random signal in [-1, 1]: three sinusoids, random frequencies and phases.
struct Wiggle {
  std::array<double, 3> freq{}, phase{};  // Hz, radians
  double at(double t_s) const;
};
Wiggle make_wiggle(Rng& rng, double base_hz);

// Consecutive sub-activities of random kinds and durations; poses blend across changes.
struct Segment {
  double start_s = 0;
  int kind = 0;
  std::array<double, 4> u{};  // per-segment random parameters in [0, 1)
};
struct Schedule {
  std::vector<Segment> segments;  // sorted by start, the first starting at or before 0
  double blend_s = 0.8;           // time to change from one sub-activity to the next
};
// Covers [0, total_s]. `kinds` < 0 alternates kinds 0 and 1 instead of drawing them;
// otherwise a kind never follows itself.
Schedule make_schedule(Rng& rng, double total_s, int kinds, double min_s, double max_s,
                       double blend_s);

// Everything random about one sequence, drawn once before the first frame.
struct Seq {
  const Body* body = nullptr;
  double amp = 1, rate = 1;  // gesture size and tempo, around 1
  int hand = kRight;         // the hand used for one-armed gestures
  double v0 = 0;             // travel speed when walking, m/s
  Schedule plan;
  std::array<Wiggle, 12> w;  // [0,4): ~0.1 Hz, [4,8): ~0.4 Hz, [8,12): ~1 Hz
  Wiggle facing;             // slow turning on the spot
};

// The segment running at t, the one before it, and the blend weight between them.
struct Phase {
  const Segment* prev;
  const Segment* cur;
  double w;
};
Phase phase_at(const Seq& q, double t_s);

// Blends a per-segment value or pose across the current change of activity.
template <class F>
auto blended(const Seq& q, double t_s, F f) {
  const Phase p = phase_at(q, t_s);
  if constexpr (std::is_same_v<decltype(f(*p.cur)), Pose>) {
    return lerp(f(*p.prev), f(*p.cur), p.w);
  } else {
    return mix(f(*p.prev), f(*p.cur), p.w);
  }
}

// Hand targets in the chest's side frame (x forward, y outward, z up; metres from the
// shoulder), and elbow poles.
inline const Vec3 kPoleBack{-1, 0.3, 0}, kPoleDown{0, 0.6, -1}, kPoleOut{-0.2, 1, -0.3};
double reach(const Body& b);                 // upper arm + forearm
Vec3 hang(const Body& b, double swing_rad);  // hanging, swung forward; elbow slightly bent
Vec3 at_mouth(const Body& b);
Vec3 at_ear(const Body& b);
Vec3 at_eyes(const Body& b);
Vec3 at_chin(const Body& b);
Vec3 on_hip(const Body& b);
Vec3 on_thigh(const Body& b);  // seated
Vec3 across_belly(const Body& b);
Vec3 in_front(double forward_m, double inward_m, double up_m);
void arm(Pose& p, const Seq& q, int side, Vec3 hand, Vec3 pole);

// Upright, arms hanging, with small breathing/sway motions.
Pose standing(const Seq& q, double t_s);
// Weight on the left leg for w > 0 (w in [-1, 1]): legs lean under the pelvis, the
// other knee relaxes.
void weight_shift(Pose& p, double w);
// depth 0 standing .. 1 on a chair: thighs level, knees at about 90 degrees.
void seat(Pose& p, const Seq& q, double depth, double t_s);
// Hip and knee flexion (radians) of one leg at gait cycle position c in [0, 1).
void leg_cycle(double c, double v_mps, double& hip, double& knee);
// Blends in walking by gait.amount: legs in antiphase, arms counter-swinging by
// swing_left / swing_right (0 keeps that arm's pose).
void add_gait(Pose& p, const Seq& q, const Gait& g, double swing_left, double swing_right);

}  // namespace liftkit::data::synth
