// The 15 action programs of the synthetic generator. Each is a speed profile (metres per
// second along a floor path) and a pose as a function of time, built from the pieces in
// synth_blocks.h. A random schedule of sub-activities (point, wave, reach, ...) gives each
// sequence its own order and timing; synth.cpp turns the motion into world positions.
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "data/synth_blocks.h"

namespace liftkit::data::synth {
namespace {

// The arm other than `side`.
int other(int side) { return 1 - side; }
int side_of(const Seq& q, const Segment& s) { return s.u[3] < 0.75 ? q.hand : other(q.hand); }

Pose directions(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  weight_shift(p, 0.6 * q.w[1].at(t));
  if (s.kind == 1) {  // point somewhere, torso and head following
    const int h = side_of(q, s);
    const double az = mix(-0.3, 1.0, s.u[0]) * q.amp, el = mix(-0.15, 0.45, s.u[1]);
    const double e = el + 0.05 * std::sin(2 * kPi * 1.4 * q.rate * t);
    const double l = 0.99 * reach(*q.body);
    arm(p, q, h, {l * std::cos(e) * std::cos(az), l * std::cos(e) * std::sin(az), l * std::sin(e)},
        kPoleDown);
    const double toward = (h == kLeft ? 1.0 : -1.0) * az;
    p.chest[2] += 0.3 * toward;
    p.neck[2] = 0.5 * toward;
  }
  add_gait(p, q, g, 1, 1);
  return p;
}

Pose discussion(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  weight_shift(p, 0.8 * q.w[2].at(t));
  p.neck[0] += 0.08 * q.w[9].at(t);
  p.chest[2] += 0.1 * q.w[6].at(t);
  // Hands wander in front of the chest, each on its own smooth random path.
  auto gesture = [&](int k) {
    return in_front(0.30 + 0.08 * q.amp * q.w[8 + k].at(t), 0.02 + 0.10 * q.amp * q.w[4 + k].at(t),
                    -0.22 + 0.12 * q.amp * q.w[9 + k].at(t));
  };
  if (s.kind == 0 || s.kind == 1) {
    arm(p, q, q.hand, gesture(0), kPoleOut);
    if (s.kind == 0) arm(p, q, other(q.hand), gesture(2), kPoleOut);
  } else if (s.kind == 2) {
    for (int h = 0; h < 2; ++h) arm(p, q, h, across_belly(*q.body), {0, 1, -0.8});
  } else if (s.kind == 3) {
    for (int h = 0; h < 2; ++h) arm(p, q, h, on_hip(*q.body), kPoleOut);
  }
  add_gait(p, q, g, 1, 1);
  return p;
}

// Hand-to-mouth cycles of `period_s`: 0 at rest, 1 at the mouth, holding `hold` of it.
// The cycle starts at a random point (borrowed from a wiggle's random phase).
double to_mouth(const Seq& q, double t, double period_s, double hold) {
  double c = t / (period_s / q.rate) + q.w[0].phase[0] / (2 * kPi);
  c -= std::floor(c);
  const double up = 0.2, down = 0.2;
  if (c < up) return smoothstep(c / up);
  if (c < up + hold) return 1;
  return 1 - smoothstep((c - up - hold) / down);
}

Pose eating(const Seq& q, const Segment& s, double t, const Gait&) {
  Pose p = standing(q, t);
  seat(p, q, 1, t);
  p.spine[0] = 0.25 + 0.05 * q.w[1].at(t);
  p.neck[0] = 0.2;
  const Vec3 table = in_front(0.34, 0.04, -0.30);
  const int h = s.kind == 0 ? q.hand : other(q.hand);  // the fork hand changes now and then
  arm(p, q, h, mix(table, at_mouth(*q.body), to_mouth(q, t, 3.2, 0.1)), kPoleDown);
  arm(p, q, other(h), table + Vec3{0.03 * std::sin(2 * kPi * 2 * t), 0, 0}, kPoleDown);
  return p;
}

Pose greeting(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  const int h = side_of(q, s);
  if (s.kind == 0) {  // wave
    arm(p, q, h, {0.12, 0.22 + 0.09 * q.amp * std::sin(2 * kPi * 2.2 * q.rate * t), 0.3},
        {0, 1, -0.6});
  } else if (s.kind == 2) {  // handshake
    arm(p, q, h, in_front(0.42, 0.08, -0.18 + 0.04 * std::sin(2 * kPi * 2.5 * t)), {-0.5, 0.6, -1});
    p.spine[0] += 0.1;
  } else if (s.kind == 3) {  // bow
    p.spine[0] += 0.35 * q.amp * mix(0.7, 1.2, s.u[0]);
    p.neck[0] += 0.25;
  }
  add_gait(p, q, g, 1, 1);
  return p;
}

Pose phoning(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  weight_shift(p, 0.7 * q.w[2].at(t));
  const int h = s.kind == 2 ? other(q.hand) : q.hand;
  arm(p, q, h, at_ear(*q.body), {0, 1, -0.7});
  p.neck[1] = (h == kLeft ? 0.12 : -0.12);
  p.neck[0] += 0.1 * q.w[6].at(t);
  if (s.u[0] < 0.4) arm(p, q, other(h), on_hip(*q.body), kPoleOut);
  add_gait(p, q, g, h == kLeft ? 0 : 1, h == kRight ? 0 : 1);
  return p;
}

Pose photo(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  if (s.kind == 0 || s.kind == 1) {  // camera at the eyes, aiming
    for (int h = 0; h < 2; ++h) arm(p, q, h, at_eyes(*q.body), {0, 1, -1});
    p.chest[2] += mix(-0.4, 0.4, s.u[0]);
    p.neck[0] = -0.05;
    if (s.kind == 1) {  // crouch
      const double k = mix(0.6, 1.3, s.u[1]);
      for (int l = 0; l < 2; ++l) {
        p.knee[l] = k;
        p.hip_flex[l] = 0.6 * k;
      }
      p.spine[0] += 0.2;
    }
  } else if (s.kind == 2) {  // look at the screen
    for (int h = 0; h < 2; ++h) arm(p, q, h, in_front(0.26, 0.1, -0.2), kPoleDown);
    p.neck[0] = 0.45;
  }
  add_gait(p, q, g, 1, 1);
  return p;
}

Pose posing(const Seq& q, const Segment& s, double t, const Gait&) {
  Pose p = standing(q, t);
  weight_shift(p, 0.3 * q.w[1].at(t));
  const Body& b = *q.body;
  const double l = 0.99 * reach(b);
  const int h = side_of(q, s);
  switch (s.kind) {
    case 0:  // hands on hips
      for (int a = 0; a < 2; ++a) arm(p, q, a, on_hip(b), kPoleOut);
      break;
    case 1:  // arms up in a V
      for (int a = 0; a < 2; ++a) arm(p, q, a, {0.1 * l, 0.45 * l, 0.88 * l}, kPoleOut);
      break;
    case 2:  // one arm up, the other on the hip
      arm(p, q, h, {0.15 * l, 0.2 * l, 0.96 * l}, kPoleOut);
      arm(p, q, other(h), on_hip(b), kPoleOut);
      break;
    case 3:  // arms out to the sides
      for (int a = 0; a < 2; ++a) arm(p, q, a, {0.05 * l, l, 0.05}, kPoleDown);
      break;
    case 4:  // lunge, arms forward
      p.hip_flex[h] = 0.7;
      p.knee[h] = 0.8;
      p.hip_flex[other(h)] = -0.3;
      p.knee[other(h)] = 0.1;
      for (int a = 0; a < 2; ++a) arm(p, q, a, in_front(0.9 * l, -0.1, 0.1), kPoleDown);
      break;
    case 5:  // thinker: hand on the chin, the other arm across
      arm(p, q, h, at_chin(b), kPoleDown);
      arm(p, q, other(h), across_belly(b), {0, 1, -0.8});
      p.neck[0] += 0.15;
      break;
    default:  // flexing: upper arms out, forearms up
      for (int a = 0; a < 2; ++a) arm(p, q, a, {0, b.upper_arm_m, b.forearm_m}, {0, 1, -1});
      break;
  }
  return p;
}

Pose purchases(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  const int h = side_of(q, s);
  // The other hand carries the basket.
  arm(p, q, other(h), in_front(0.26, -0.05, -0.3), kPoleBack);
  if (s.kind == 1) {  // reach up to a shelf
    arm(p, q, h, in_front(0.45, 0.0, 0.12 + 0.18 * s.u[0]), kPoleDown);
  } else if (s.kind == 2) {  // reach down, bending
    p.spine[0] += 0.5 + 0.3 * s.u[0];
    for (int l = 0; l < 2; ++l) p.knee[l] = p.hip_flex[l] = 0.3 * s.u[1];
    arm(p, q, h, in_front(0.35, 0.0, -0.52), kPoleBack);
  } else if (s.kind == 3) {  // inspect an item
    for (int a = 0; a < 2; ++a) arm(p, q, a, in_front(0.28, 0.08, -0.2), kPoleDown);
    p.neck[0] = 0.4;
  }
  add_gait(p, q, g, 0.6, 0.6);
  return p;
}

Pose sitting(const Seq& q, const Segment& s, double t, const Gait&) {
  Pose p = standing(q, t);
  seat(p, q, 1, t);
  for (int a = 0; a < 2; ++a) arm(p, q, a, on_thigh(*q.body), kPoleBack);
  const int h = side_of(q, s);
  switch (s.kind) {
    case 1:  // lean back, arms crossed
      p.spine[0] = -0.15;
      for (int a = 0; a < 2; ++a) arm(p, q, a, across_belly(*q.body), {0, 1, -0.8});
      break;
    case 2:  // lean forward, elbows on knees
      p.spine[0] = 0.45;
      for (int a = 0; a < 2; ++a) arm(p, q, a, in_front(0.32, 0.12, -0.4), kPoleDown);
      break;
    case 3:  // phone in the hands, looking down
      for (int a = 0; a < 2; ++a) arm(p, q, a, in_front(0.28, 0.1, -0.28), kPoleDown);
      p.neck[0] = 0.5;
      break;
    case 4:  // chin on a hand
      p.spine[0] = 0.25;
      arm(p, q, h, at_chin(*q.body), kPoleDown);
      break;
    case 5:  // stretch
      for (int a = 0; a < 2; ++a) arm(p, q, a, {0.1, 0.15, 0.95 * reach(*q.body)}, kPoleOut);
      p.spine[0] = -0.1;
      break;
    default:
      break;
  }
  return p;
}

Pose sitting_down(const Seq& q, const Segment&, double t, const Gait&) {
  // Kinds alternate 0 standing / 1 seated; the blend between them is the motion itself,
  // so the seated depth is this segment's kind blended from the previous one's.
  const Phase ph = phase_at(q, t);
  const double depth = mix(ph.prev->kind, ph.cur->kind, ph.w);
  Pose p = standing(q, t);
  seat(p, q, depth, t);
  const double transit = std::sin(kPi * depth);  // lean forward while getting up or down
  p.spine[0] += 0.55 * transit + 0.15 * depth * q.w[1].at(t);
  for (int a = 0; a < 2; ++a)
    arm(p, q, a, mix(hang(*q.body, 0.3 * transit), on_thigh(*q.body), depth), kPoleBack);
  return p;
}

Pose smoking(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  weight_shift(p, 0.7 * q.w[3].at(t));
  const Vec3 hold = in_front(0.16, -0.02, -0.22);
  const double up = s.kind == 0 ? to_mouth(q, t, 5.0, 0.25) : 0.0;
  arm(p, q, q.hand, mix(hold, at_mouth(*q.body), up), kPoleDown);
  if (s.u[0] < 0.6) arm(p, q, other(q.hand), across_belly(*q.body), {0, 1, -0.3});
  p.neck[0] -= 0.1 * up;  // head tips back a little on the puff
  add_gait(p, q, g, q.hand == kLeft ? 0 : 1, q.hand == kRight ? 0 : 1);
  return p;
}

Pose waiting(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  weight_shift(p, q.w[0].at(t));
  p.neck[2] = 0.5 * q.w[1].at(t);  // looking around
  for (int a = 0; a < 2; ++a) {
    if (s.kind == 1) arm(p, q, a, across_belly(*q.body), {0, 1, -0.8});
    if (s.kind == 2) arm(p, q, a, {-0.15, -q.body->shoulder_half_width_m + 0.06, -0.42}, kPoleOut);
    if (s.kind == 3) arm(p, q, a, on_hip(*q.body), kPoleOut);
  }
  add_gait(p, q, g, 1, 1);
  return p;
}

Pose walk_dog(const Seq& q, const Segment&, double t, const Gait& g) {
  Pose p = standing(q, t);
  p.spine[0] += 0.08;
  p.neck = {0.35, 0, 0.3 * q.w[5].at(t)};  // watching the dog
  const Vec3 leash =
      in_front(0.32, -0.05, -0.42) + Vec3{0.05 * q.w[8].at(t), 0, 0.05 * q.w[9].at(t)};
  arm(p, q, q.hand, leash, kPoleBack);
  add_gait(p, q, g, q.hand == kLeft ? 0 : 1, q.hand == kRight ? 0 : 1);
  return p;
}

Pose walking(const Seq& q, const Segment&, double t, const Gait& g) {
  Pose p = standing(q, t);
  add_gait(p, q, g, 1, 1);
  return p;
}

Pose walk_together(const Seq& q, const Segment& s, double t, const Gait& g) {
  Pose p = standing(q, t);
  const double toward = q.hand == kLeft ? 1.0 : -1.0;  // the partner's side
  p.neck[2] = toward * (0.35 + 0.15 * q.w[4].at(t));
  if (s.kind == 1) arm(p, q, q.hand, in_front(0.3, 0.0, -0.25 + 0.08 * q.w[8].at(t)), kPoleOut);
  add_gait(p, q, g, s.kind == 1 && q.hand == kLeft ? 0 : 0.6,
           s.kind == 1 && q.hand == kRight ? 0 : 0.6);
  return p;
}

// ---- the table ---------------------------------------------------------------------------

using SpeedFn = double (*)(const Seq&, const Segment&);
using PoseFn = Pose (*)(const Seq&, const Segment&, double, const Gait&);

struct Program {
  const char* type;
  PathKind path;
  int kinds;            // sub-activity kinds; -1 alternates 0 and 1
  double min_s, max_s;  // sub-activity durations
  double blend_s;       // time to change from one to the next
  double turn;          // radians of slow turning on the spot
  double v0_lo, v0_hi;  // walking speed range, m/s (0 for actions that never walk)
  SpeedFn speed;
  PoseFn pose;
};

double still(const Seq&, const Segment&) { return 0.0; }
double always(const Seq& q, const Segment&) { return q.v0; }
template <int kWalkKind>
double walks_in(const Seq& q, const Segment& s) {
  return s.kind == kWalkKind ? q.v0 : 0.0;
}
double dog_speed(const Seq& q, const Segment& s) {
  return s.kind == 0 ? q.v0 : s.kind == 1 ? 0.0 : 0.45 * q.v0;  // walk, stop to sniff, dawdle
}

const Program kPrograms[] = {
    {"Directions", PathKind::kWander, 3, 2.0, 4.0, 0.7, 0.8, 0.5, 0.7, walks_in<2>, directions},
    {"Discussion", PathKind::kWander, 5, 2.0, 5.0, 0.9, 0.8, 0.3, 0.5, walks_in<4>, discussion},
    {"Eating", PathKind::kWander, 2, 4.0, 9.0, 0.8, 0.1, 0, 0, still, eating},
    {"Greeting", PathKind::kWander, 5, 1.5, 3.5, 0.6, 0.8, 0.7, 0.9, walks_in<1>, greeting},
    {"Phoning", PathKind::kWander, 3, 3.0, 6.0, 0.8, 0.9, 0.4, 0.6, walks_in<1>, phoning},
    {"Photo", PathKind::kWander, 4, 1.5, 4.0, 0.7, 0.8, 0.4, 0.6, walks_in<3>, photo},
    {"Posing", PathKind::kWander, 7, 2.5, 4.5, 1.0, 0.6, 0, 0, still, posing},
    {"Purchases", PathKind::kWander, 4, 1.5, 3.5, 0.7, 0.8, 0.45, 0.65, walks_in<0>, purchases},
    {"Sitting", PathKind::kWander, 6, 3.0, 7.0, 1.0, 0.1, 0, 0, still, sitting},
    {"SittingDown", PathKind::kWander, -1, 2.5, 4.5, 1.6, 0.1, 0, 0, still, sitting_down},
    {"Smoking", PathKind::kWander, 3, 3.0, 7.0, 0.8, 0.8, 0.3, 0.5, walks_in<2>, smoking},
    {"Waiting", PathKind::kWander, 5, 2.5, 6.0, 0.9, 0.9, 0.3, 0.45, walks_in<4>, waiting},
    {"WalkDog", PathKind::kWobblyLoop, 3, 1.5, 5.0, 0.8, 0.3, 0.7, 1.0, dog_speed, walk_dog},
    {"Walking", PathKind::kLoop, 1, 5.0, 10.0, 0.8, 0.3, 1.1, 1.45, always, walking},
    {"WalkTogether", PathKind::kFigureEight, 2, 3.0, 6.0, 0.8, 0.3, 0.85, 1.1, always,
     walk_together},
};

class ProgramMotion final : public Motion {
 public:
  ProgramMotion(const Program& program, Seq seq) : program_(program), q_(std::move(seq)) {}
  PathKind path() const override { return program_.path; }
  double speed_mps(double t) const override {
    return blended(q_, t, [&](const Segment& s) { return program_.speed(q_, s); });
  }
  double turn_rad(double t) const override { return program_.turn * q_.facing.at(t); }
  Pose pose(double t, const Gait& g) const override {
    return blended(q_, t, [&](const Segment& s) { return program_.pose(q_, s, t, g); });
  }

 private:
  const Program& program_;
  Seq q_;
};

}  // namespace

std::unique_ptr<Motion> make_motion(const Body& body, const std::string& type, Rng& rng,
                                    double duration_s) {
  for (const Program& p : kPrograms) {
    if (type != p.type) continue;
    Seq q;
    q.body = &body;
    q.amp = rng.uniform(0.8, 1.2);
    q.rate = rng.uniform(0.85, 1.15);
    q.hand = rng.uniform() < 0.8 ? kRight : kLeft;
    q.v0 = rng.uniform(p.v0_lo, p.v0_hi);
    for (size_t i = 0; i < q.w.size(); ++i)
      q.w[i] = make_wiggle(rng, i < 4 ? 0.1 : i < 8 ? 0.4 : 1.0);
    q.facing = make_wiggle(rng, 0.04);
    q.plan = make_schedule(rng, duration_s, p.kinds, p.min_s, p.max_s, p.blend_s);
    return std::make_unique<ProgramMotion>(p, std::move(q));
  }
  LIFTKIT_ASSERT(false, "no motion program for action type '" + type + "'");
  return nullptr;
}

}  // namespace liftkit::data::synth
