// The synthetic body: portable random numbers, per-subject bone lengths, and forward
// kinematics of the 17-joint Human3.6M tree (legs and torso by joint angles, arms by
// two-bone IK), so every bone keeps its length in every frame.
#include "data/synth_motion.h"

#include <algorithm>
#include <cmath>

#include "core/numbers.h"
#include "core/error.h"

namespace liftkit::data::synth {
namespace {

Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

struct Mat3 {
  double m[3][3];
  Vec3 operator*(Vec3 v) const {
    return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
  }
  Mat3 operator*(const Mat3& o) const {
    Mat3 r{};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) r.m[i][j] += m[i][k] * o.m[k][j];
    return r;
  }
};

Mat3 rot_x(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {{{1, 0, 0}, {0, c, -s}, {0, s, c}}};
}
Mat3 rot_y(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {{{c, 0, s}, {0, 1, 0}, {-s, 0, c}}};
}
Mat3 rot_z(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {{{c, -s, 0}, {s, c, 0}, {0, 0, 1}}};
}

// Torso-style joint: {bend forward, bend left, turn left}. rot_y(+a) tips +z towards +x;
// rot_x(-a) tips +z towards +y.
Mat3 torso_rotation(const std::array<double, 3>& a) {
  return rot_z(a[2]) * rot_y(a[0]) * rot_x(-a[1]);
}

Vec3 unit(Vec3 a) {
  const double n = norm(a);
  LIFTKIT_ASSERT(n > 1e-12, "zero-length direction");
  return (1.0 / n) * a;
}

double jitter(Rng& rng, double spread) {
  return 1.0 + std::clamp(spread * rng.normal(), -2 * spread, 2 * spread);
}

}  // namespace

double Rng::uniform() { return double(engine_() >> 11) * (1.0 / 9007199254740992.0); }

double Rng::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = uniform();
  while (u1 <= 0.0) u1 = uniform();
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  spare_ = r * std::sin(2.0 * kPi * u2);
  has_spare_ = true;
  return r * std::cos(2.0 * kPi * u2);
}

int Rng::index(int n) {
  LIFTKIT_ASSERT(n > 0, "Rng::index needs n > 0");
  return std::min(n - 1, int(uniform() * n));
}

uint64_t stream_seed(uint64_t seed, const std::vector<std::string>& parts) {
  uint64_t h = 14695981039346656037ull;  // FNV-1a offset basis
  auto eat = [&h](unsigned char c) {
    h ^= c;
    h *= 1099511628211ull;
  };
  for (int i = 0; i < 8; ++i) eat(static_cast<unsigned char>(seed >> (8 * i)));
  for (const auto& p : parts) {
    for (char c : p) eat(static_cast<unsigned char>(c));
    eat(0xff);  // separator: {"ab","c"} and {"a","bc"} differ
  }
  // splitmix64 finaliser spreads FNV's weak low bits over the whole word.
  h += 0x9e3779b97f4a7c15ull;
  h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ull;
  h = (h ^ (h >> 27)) * 0x94d049bb133111ebull;
  return h ^ (h >> 31);
}

Body make_body(Rng& rng) {
  Body b;
  // Nominal adult segments (metres), varied independently, then scaled to the height.
  const double build = jitter(rng, 0.05);  // broad or narrow frame
  double ankle = 0.08 * jitter(rng, 0.05), shin = 0.44 * jitter(rng, 0.04),
         thigh = 0.45 * jitter(rng, 0.04), spine_low = 0.23 * jitter(rng, 0.05),
         spine_up = 0.25 * jitter(rng, 0.05), neck = 0.11 * jitter(rng, 0.06),
         head = 0.115 * jitter(rng, 0.05), crown = 0.09 * jitter(rng, 0.05);
  double upper_arm = 0.28 * jitter(rng, 0.04), forearm = 0.25 * jitter(rng, 0.04);
  double hip_w = 0.13 * build * jitter(rng, 0.03), shoulder_w = 0.16 * build * jitter(rng, 0.03);
  const double nominal = ankle + shin + thigh + spine_low + spine_up + neck + head + crown;
  const double height = rng.uniform(1.60, 1.85);
  const double s = height / nominal;
  ankle *= s, shin *= s, thigh *= s, spine_low *= s, spine_up *= s, neck *= s, head *= s;
  upper_arm *= s, forearm *= s, hip_w *= s, shoulder_w *= s;

  b.offset[1] = {0, -hip_w, 0};
  b.offset[2] = {0, 0, -thigh};
  b.offset[3] = {0, 0, -shin};
  b.offset[4] = {0, hip_w, 0};
  b.offset[5] = {0, 0, -thigh};
  b.offset[6] = {0, 0, -shin};
  b.offset[7] = {0.01 * s, 0, spine_low};
  b.offset[8] = {0, 0, spine_up};
  b.offset[9] = {0.04 * s, 0, neck};  // Human3.6M's "neck/nose" sits in front of the neck
  b.offset[10] = {-0.01 * s, 0, head};
  b.offset[11] = {-0.01 * s, shoulder_w, -0.03 * s};
  b.offset[12] = {0, 0, -upper_arm};
  b.offset[13] = {0, 0, -forearm};
  b.offset[14] = {-0.01 * s, -shoulder_w, -0.03 * s};
  b.offset[15] = {0, 0, -upper_arm};
  b.offset[16] = {0, 0, -forearm};
  b.ankle_height_m = ankle;
  b.height_m = height;
  b.thigh_m = thigh;
  b.shin_m = shin;
  b.upper_arm_m = upper_arm;
  b.forearm_m = forearm;
  b.hip_half_width_m = hip_w;
  b.shoulder_half_width_m = shoulder_w;
  b.neck_m = neck;
  return b;
}

void aim_arm(Pose& p, const Body& b, int side, Vec3 hand, Vec3 pole) {
  const double l1 = b.upper_arm_m, l2 = b.forearm_m;
  double dist = norm(hand);
  const Vec3 u = dist > 1e-9 ? (1.0 / dist) * hand : Vec3{0, 0, -1};
  dist = std::clamp(dist, std::abs(l1 - l2) + 0.02, 0.995 * (l1 + l2));
  // Elbow at a along the shoulder-wrist line and h off it, towards the pole.
  const double a = (l1 * l1 - l2 * l2 + dist * dist) / (2 * dist);
  const double h = std::sqrt(std::max(0.0, l1 * l1 - a * a));
  Vec3 n = pole - dot(pole, u) * u;
  if (norm(n) < 1e-6) {  // pole along the arm: any perpendicular will do
    n = cross(u, Vec3{1, 0, 0});
    if (norm(n) < 1e-6) n = cross(u, Vec3{0, 0, 1});
  }
  const Vec3 elbow = a * u + h * unit(n);
  p.upper_arm[side] = unit(elbow);
  p.forearm[side] = unit(dist * u - elbow);
}

Vec3 slerp(Vec3 a, Vec3 b, double w) {
  const double c = std::clamp(dot(a, b), -1.0, 1.0);
  const double angle = std::acos(c);
  if (angle < 1e-9) return a;
  Vec3 perp = b - c * a;    // the direction b lies in, seen from a
  if (norm(perp) < 1e-9) {  // opposite: turn about any perpendicular
    perp = cross(a, Vec3{1, 0, 0});
    if (norm(perp) < 1e-6) perp = cross(a, Vec3{0, 0, 1});
  }
  return unit(std::cos(w * angle) * a + std::sin(w * angle) * unit(perp));
}

Pose lerp(const Pose& a, const Pose& b, double w) {
  auto mix = [w](double x, double y) { return x + w * (y - x); };
  Pose r;
  r.pelvis_pitch = mix(a.pelvis_pitch, b.pelvis_pitch);
  r.pelvis_roll = mix(a.pelvis_roll, b.pelvis_roll);
  for (int i = 0; i < 3; ++i) {
    r.spine[i] = mix(a.spine[i], b.spine[i]);
    r.chest[i] = mix(a.chest[i], b.chest[i]);
    r.neck[i] = mix(a.neck[i], b.neck[i]);
  }
  for (int s = 0; s < 2; ++s) {
    r.hip_flex[s] = mix(a.hip_flex[s], b.hip_flex[s]);
    r.hip_abd[s] = mix(a.hip_abd[s], b.hip_abd[s]);
    r.hip_out[s] = mix(a.hip_out[s], b.hip_out[s]);
    r.knee[s] = mix(a.knee[s], b.knee[s]);
    r.upper_arm[s] = slerp(a.upper_arm[s], b.upper_arm[s], w);
    r.forearm[s] = slerp(a.forearm[s], b.forearm[s], w);
  }
  return r;
}

void forward_kinematics(const Body& body, const Pose& p, double heading, std::array<Vec3, 17>& j) {
  const auto& o = body.offset;
  const Mat3 pelvis = rot_z(heading) * rot_y(p.pelvis_pitch) * rot_x(-p.pelvis_roll);
  j[0] = {0, 0, 0};

  // Legs: hip flexion swings the thigh forward, abduction outward, hip_out turns the
  // thigh outward about the vertical (spreads the knees when seated); the knee folds back.
  const int hip[2] = {4, 1};
  for (int s = 0; s < 2; ++s) {
    const double side = s == kLeft ? 1.0 : -1.0;
    const int h = hip[s];
    j[h] = j[0] + pelvis * o[h];
    const Mat3 thigh =
        pelvis * rot_z(side * p.hip_out[s]) * rot_x(side * p.hip_abd[s]) * rot_y(-p.hip_flex[s]);
    j[h + 1] = j[h] + thigh * o[h + 1];
    const Mat3 shin = thigh * rot_y(p.knee[s]);
    j[h + 2] = j[h + 1] + shin * o[h + 2];
  }

  const Mat3 spine = pelvis * torso_rotation(p.spine);
  j[7] = j[0] + pelvis * o[7];
  j[8] = j[7] + spine * o[8];
  const Mat3 chest = spine * torso_rotation(p.chest);
  j[9] = j[8] + chest * o[9];
  j[10] = j[9] + chest * torso_rotation(p.neck) * o[10];

  const int shoulder[2] = {11, 14};
  for (int s = 0; s < 2; ++s) {
    const double side = s == kLeft ? 1.0 : -1.0;
    const int sh = shoulder[s];
    j[sh] = j[8] + chest * o[sh];
    const Vec3 upper{p.upper_arm[s].x, side * p.upper_arm[s].y, p.upper_arm[s].z};
    const Vec3 fore{p.forearm[s].x, side * p.forearm[s].y, p.forearm[s].z};
    j[sh + 1] = j[sh] + body.upper_arm_m * (chest * upper);
    j[sh + 2] = j[sh + 1] + body.forearm_m * (chest * fore);
  }
}

}  // namespace liftkit::data::synth
