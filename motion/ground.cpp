// Floor fit and levelling (see ground.h).
#include "motion/ground.h"

#include <Eigen/Dense>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "core/numbers.h"
#include "data/h36m.h"

namespace liftkit::motion {

GroundReport level_on_ground(data::FloatArray& positions) {
  LIFTKIT_ASSERT(positions.rank() == 3 && positions.dim(1) == data::h36m::kJointCount && positions.dim(2) == 3,
                 "level_on_ground: positions must be [T, 17, 3]");
  const int64_t T = positions.dim(0), J = positions.dim(1);
  GroundReport report;
  // The lower foot of each frame (larger y: the camera's y points down).
  std::vector<Eigen::Vector3d> contacts;
  contacts.reserve(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) {
    const float* f = positions.data() + t * J * 3;
    const float* r = f + data::h36m::kRFoot * 3;
    const float* l = f + data::h36m::kLFoot * 3;
    const float* low = r[1] >= l[1] ? r : l;
    contacts.emplace_back(low[0], low[1], low[2]);
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : contacts) mean += p;
  mean /= static_cast<double>(contacts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : contacts) cov += (p - mean) * (p - mean).transpose();
  cov /= static_cast<double>(contacts.size());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);  // eigenvalues ascending
  // The floor's extent: the contact points' spread along its second direction.
  const double across = 2.0 * std::sqrt(std::max(0.0, eig.eigenvalues()[1]));
  if (T < 2 || across < 0.3) {
    report.reason = "the feet cover too little floor to fit a plane (a motion in place)";
    return report;
  }
  Eigen::Vector3d normal = eig.eigenvectors().col(0);
  const Eigen::Vector3d up(0, -1, 0);
  if (normal.dot(up) < 0) normal = -normal;
  report.tilt_deg = std::acos(std::clamp(normal.dot(up), -1.0, 1.0)) * kRadToDeg;
  report.residual_mm = 1000.0 * std::sqrt(std::max(0.0, eig.eigenvalues()[0]));
  if (report.tilt_deg > 45.0) {
    report.reason = "the fitted plane is tilted more than 45 degrees from the camera's up";
    return report;
  }
  // The rotation taking the normal to up (Rodrigues about normal x up), then the floor to y = 0.
  const Eigen::Vector3d axis = normal.cross(up);
  const double s = axis.norm(), c = normal.dot(up);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (s > 1e-12) {
    Eigen::Matrix3d k;
    const Eigen::Vector3d a = axis / s;
    k << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
    R += s * k + (1 - c) * k * k;
  }
  const double floor_y = (R * mean).y();
  float* p = positions.data();
  for (int64_t i = 0; i < T * J; ++i, p += 3) {
    Eigen::Vector3d v = R * Eigen::Vector3d(p[0], p[1], p[2]);
    p[0] = static_cast<float>(v.x());
    p[1] = static_cast<float>(v.y() - floor_y);
    p[2] = static_cast<float>(v.z());
  }
  report.levelled = true;
  return report;
}

std::string describe_ground(const GroundReport& report, bool enabled) {
  if (!enabled) return "ground: off (--ground off): the motion keeps the camera's frame";
  if (!report.levelled) return "ground: not levelled: " + report.reason;
  return fmt::format("ground: levelled (the floor was tilted {:.1f} deg from the camera's up; contact points within "
                     "{:.0f} mm RMS of it)",
                     report.tilt_deg, report.residual_mm);
}

}  // namespace liftkit::motion
