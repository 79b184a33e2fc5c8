// Internal to the synthetic generator (synth.cpp): portable random numbers, a 17-joint
// body with per-subject bone lengths, a pose posed by forward kinematics (arms by two-bone
// IK onto hand targets), and the per-action motion programs (synth_actions.cpp).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace liftkit::data::synth {

// Random numbers identical with every standard library: std::mt19937_64's output sequence
// is fixed by the standard, but its distributions are not, so they are written here.
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}
  double uniform();  // [0, 1), 53 random bits
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  double normal();   // N(0, 1), Box-Muller
  int index(int n);  // uniform in [0, n)
  uint64_t bits() { return engine_(); }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// A seed for one named stream: FNV-1a over the parts, finished with splitmix64, so that
// e.g. the noise of one camera and the motion of one action never share random numbers.
uint64_t stream_seed(uint64_t seed, const std::vector<std::string>& parts);

struct Vec3 {
  double x = 0, y = 0, z = 0;
};

// The skeleton's rest offsets in the body frame (x forward, y left, z up), metres.
struct Body {
  std::array<Vec3, 17> offset;   // joint j relative to its parent; offset[0] unused
  double ankle_height_m = 0.08;  // ankle joint above the floor when the foot is flat
  double height_m = 1.75;        // floor to crown, standing
  double thigh_m = 0, shin_m = 0, upper_arm_m = 0, forearm_m = 0;
  double hip_half_width_m = 0, shoulder_half_width_m = 0, neck_m = 0;
};

// Adult proportions, height 1.60-1.85 m, each segment varied by a few percent.
Body make_body(Rng& rng);

// Joint angles in radians, and the arms as bone directions in the chest's "side frame":
// x forward, y outward (left for the left arm, right for the right), z up. Arms are set
// by aim_arm() and blend direction-wise, so an elbow never flips while a hand moves.
struct Pose {
  double pelvis_pitch = 0, pelvis_roll = 0;        // + leans forward / to the left
  std::array<double, 3> spine{}, chest{}, neck{};  // bend forward, bend left, turn left
  std::array<double, 2> hip_flex{}, hip_abd{}, hip_out{}, knee{};  // [left, right]
  std::array<Vec3, 2> upper_arm{{{0, 0, -1}, {0, 0, -1}}};         // unit, [left, right]
  std::array<Vec3, 2> forearm{{{0, 0, -1}, {0, 0, -1}}};           // unit, [left, right]
};
inline constexpr int kLeft = 0, kRight = 1;

// Two-bone IK: points arm `side` so the wrist reaches `hand` (side frame, metres from the
// shoulder; clamped to the arm's reach) with the elbow bent towards `pole`.
void aim_arm(Pose& pose, const Body& body, int side, Vec3 hand, Vec3 pole);

// Spherical interpolation of two unit vectors: constant turning rate.
Vec3 slerp(Vec3 a, Vec3 b, double w);

Pose lerp(const Pose& a, const Pose& b, double w);

// Joint positions [17] with the root at the origin, facing `heading` (radians, CCW from
// world +x), z up; the caller lifts the result onto the floor.
void forward_kinematics(const Body& body, const Pose& pose, double heading,
                        std::array<Vec3, 17>& joints);

// Where the walking cycle is: phase in radians (left heel strikes at 0 mod 2 pi, the
// right at pi), amount 0 when standing still .. 1 when walking, speed in metres per second.
struct Gait {
  double phase = 0, amount = 0, speed_mps = 0;
};
// Peak hip swing (radians) at walking speed v: 0.5 at 1.4 m/s.
inline double gait_hip_amplitude(double v_mps) { return 0.15 + 0.25 * std::min(v_mps, 1.5); }
// Part of the cycle a foot is on the floor (real walking: about 60 percent).
inline constexpr double kStanceFraction = 0.6;
// Metres travelled per gait cycle: the planted foot sweeps 2 L sin(amplitude) under the
// hip while the body covers kStanceFraction of a stride, so stance feet do not slide.
inline double stride_m(double leg_m, double v_mps) {
  return 2 * leg_m * std::sin(gait_hip_amplitude(v_mps)) / kStanceFraction;
}

// Floor paths the root follows while travelling.
enum class PathKind { kWander, kLoop, kFigureEight, kWobblyLoop };

// One action's motion program with its per-sequence randomness already drawn
// (synth_actions.cpp). The caller integrates travel along the path and the gait phase.
class Motion {
 public:
  virtual ~Motion() = default;
  virtual PathKind path() const = 0;
  virtual double speed_mps(double t_s) const = 0;  // travel speed along the path
  virtual double turn_rad(double t_s) const = 0;   // slow turning while not travelling
  virtual Pose pose(double t_s, const Gait& gait) const = 0;
};

// `type` is one of h36m_action_types(); throws InternalError for any other.
std::unique_ptr<Motion> make_motion(const Body& body, const std::string& type, Rng& rng,
                                    double duration_s);

}  // namespace liftkit::data::synth
