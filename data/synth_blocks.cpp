// Building blocks of the synthetic action programs: smooth random signals, schedules of
// sub-activities, standing, weight shifts, seating, walking, and hand targets.
#include "data/synth_blocks.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace liftkit::data::synth {

double Wiggle::at(double t) const {
  return 0.6 * std::sin(2 * kPi * freq[0] * t + phase[0]) +
         0.3 * std::sin(2 * kPi * freq[1] * t + phase[1]) +
         0.1 * std::sin(2 * kPi * freq[2] * t + phase[2]);
}

Wiggle make_wiggle(Rng& rng, double base_hz) {
  Wiggle w;
  for (int i = 0; i < 3; ++i) {
    w.freq[i] = base_hz * (1.0 + 1.7 * i) * rng.uniform(0.8, 1.25);
    w.phase[i] = rng.uniform(0, 2 * kPi);
  }
  return w;
}

Schedule make_schedule(Rng& rng, double total_s, int kinds, double min_s, double max_s,
                       double blend_s) {
  Schedule s;
  s.blend_s = blend_s;
  double t = -rng.uniform(0, min_s);  // the sequence starts inside a segment
  int last = -1;
  while (t < total_s + 1e-9) {
    Segment seg;
    seg.start_s = t;
    if (kinds < 0) {
      seg.kind = last < 0 ? rng.index(2) : 1 - last;
    } else {
      seg.kind = rng.index(kinds);
      if (kinds > 1 && seg.kind == last) seg.kind = (seg.kind + 1 + rng.index(kinds - 1)) % kinds;
    }
    for (double& u : seg.u) u = rng.uniform();
    s.segments.push_back(seg);
    last = seg.kind;
    t += rng.uniform(min_s, max_s);
  }
  return s;
}

Phase phase_at(const Seq& q, double t) {
  const auto& segs = q.plan.segments;
  auto it = std::upper_bound(segs.begin(), segs.end(), t,
                             [](double v, const Segment& s) { return v < s.start_s; });
  LIFTKIT_ASSERT(it != segs.begin(), "schedule starts after the sequence");
  const size_t i = size_t(it - segs.begin()) - 1;
  const Segment* prev = i > 0 ? &segs[i - 1] : &segs[i];
  return {prev, &segs[i], smoothstep((t - segs[i].start_s) / q.plan.blend_s)};
}

// Hand targets: side frame of the chest, metres from the shoulder (see Pose).
double reach(const Body& b) { return b.upper_arm_m + b.forearm_m; }
Vec3 hang(const Body& b, double swing) {
  const double l = 0.96 * reach(b);
  return {l * std::sin(swing), 0.07, -l * std::cos(swing)};
}
Vec3 at_mouth(const Body& b) { return {0.16, -b.shoulder_half_width_m + 0.03, b.neck_m - 0.04}; }
Vec3 at_ear(const Body& b) { return {0.05, -b.shoulder_half_width_m + 0.11, b.neck_m - 0.02}; }
Vec3 at_eyes(const Body& b) { return {0.24, -b.shoulder_half_width_m + 0.07, b.neck_m + 0.02}; }
Vec3 at_chin(const Body& b) { return {0.13, -b.shoulder_half_width_m + 0.03, b.neck_m - 0.08}; }
Vec3 on_hip(const Body& b) {
  return {0.0, b.hip_half_width_m - b.shoulder_half_width_m + 0.08, -0.42 * b.height_m / 1.75};
}
Vec3 across_belly(const Body& b) { return {0.22, -1.3 * b.shoulder_half_width_m, -0.3}; }
Vec3 in_front(double fwd, double in, double up) { return {fwd, -in, up}; }

void arm(Pose& p, const Seq& q, int side, Vec3 hand, Vec3 pole) {
  aim_arm(p, *q.body, side, hand, pole);
}

Pose standing(const Seq& q, double t) {
  Pose p;
  p.spine = {0.03 + 0.02 * q.w[4].at(t), 0.02 * q.w[1].at(t), 0.03 * q.w[2].at(t)};
  p.chest = {0.02, 0, 0.02 * q.w[3].at(t)};
  p.neck = {-0.04 + 0.06 * q.w[5].at(t), 0, 0.15 * q.w[0].at(t)};
  for (int s = 0; s < 2; ++s) {
    p.hip_flex[s] = 0.02;
    p.hip_abd[s] = 0.05;
    p.hip_out[s] = 0.08;
    p.knee[s] = 0.05;
    arm(p, q, s, hang(*q.body, 0.04), kPoleBack);
  }
  return p;
}

void weight_shift(Pose& p, double w) {
  const double beta = 0.06 * w;
  p.hip_abd[kLeft] -= beta;
  p.hip_abd[kRight] += beta;
  p.knee[kRight] += 0.2 * std::max(0.0, w);
  p.knee[kLeft] += 0.2 * std::max(0.0, -w);
  p.pelvis_roll += 0.04 * w;
  p.spine[1] -= 0.05 * w;
}

void seat(Pose& p, const Seq& q, double depth, double t) {
  for (int s = 0; s < 2; ++s) {
    p.hip_flex[s] = mix(p.hip_flex[s], 1.5 + 0.05 * q.w[s].at(t), depth);
    p.knee[s] = mix(p.knee[s], 1.5 + 0.12 * q.w[2 + s].at(t), depth);
    p.hip_out[s] = mix(p.hip_out[s], 0.15, depth);
    p.hip_abd[s] = mix(p.hip_abd[s], 0.03, depth);
  }
}
Vec3 on_thigh(const Body& b) {
  return {0.3, b.hip_half_width_m - b.shoulder_half_width_m + 0.03, -0.36 * b.height_m / 1.75};
}

// Hip flexion (radians) and knee flexion of one leg at gait cycle position c in [0, 1):
// heel strike at 0, stance until kStance with the hip extending at a constant rate (so the
// planted foot keeps still under a root moving at constant speed), then swing.
void leg_cycle(double c, double v, double& hip, double& knee) {
  const double a = gait_hip_amplitude(v);
  const double peak_knee = 0.3 + 0.3 * std::min(v, 1.5);  // ~50 degrees at 1.4 m/s
  if (c < kStanceFraction) {
    hip = a * (1 - 2 * c / kStanceFraction);
    knee = 0.08 + 0.1 * std::sin(kPi * c / kStanceFraction);
  } else {
    const double sw = (c - kStanceFraction) / (1 - kStanceFraction);
    hip = -a + 2 * a * smoothstep(sw);
    knee = 0.08 + peak_knee * std::pow(std::sin(kPi * sw), 2);
  }
}

void add_gait(Pose& p, const Seq& q, const Gait& g, double swing_left, double swing_right) {
  const double w = g.amount, v = g.speed_mps;
  const double swing[2] = {swing_left, swing_right};
  double hip_left = 0;
  for (int s = 0; s < 2; ++s) {
    double c = (g.phase + (s == kRight ? kPi : 0.0)) / (2 * kPi);
    c -= std::floor(c);
    double hip, knee;
    leg_cycle(c, v, hip, knee);
    if (s == kLeft) hip_left = hip;
    p.hip_flex[s] = mix(p.hip_flex[s], hip, w);
    p.knee[s] = mix(p.knee[s], knee, w);
    p.hip_abd[s] = mix(p.hip_abd[s], 0.03, w);
    const double k = w * swing[s];
    if (k <= 0) continue;
    Pose swung;
    arm(swung, q, s, hang(*q.body, -0.8 * hip), kPoleBack);
    p.upper_arm[s] = slerp(p.upper_arm[s], swung.upper_arm[s], k);
    p.forearm[s] = slerp(p.forearm[s], swung.forearm[s], k);
  }
  p.chest[2] += w * 0.25 * hip_left;  // shoulders turn against the pelvis
  p.spine[0] += w * 0.05 * v;
}

}  // namespace liftkit::data::synth
