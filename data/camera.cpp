// Camera geometry in Human3.6M's conventions (see camera.h): rigid transforms from the
// orientation quaternion, distorted pinhole projection, and screen normalisation.
#include "data/camera.h"

#include <array>
#include <cmath>
#include <string>

#include "core/error.h"

namespace liftkit::data {
namespace {

using Mat3 = std::array<std::array<double, 3>, 3>;

// Rotation matrix of the quaternion (w, x, y, z), computed in double. The published
// quaternions are float32 and a few 1e-8 off unit norm; normalising first makes R
// exactly orthonormal (up to rounding), so world -> camera -> world is an identity.
Mat3 rotation_of(const std::array<float, 4>& q) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  const double norm = std::sqrt(w * w + x * x + y * y + z * z);
  LIFTKIT_ASSERT(norm > 1e-6, "camera orientation quaternion has zero norm");
  w /= norm;
  x /= norm;
  y /= norm;
  z /= norm;
  Mat3 r;
  r[0] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)};
  r[1] = {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)};
  r[2] = {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
  return r;
}

}  // namespace

void world_to_camera(const Camera& cam, const float* world, float* camera, size_t n) {
  const Mat3 r = rotation_of(cam.orientation);
  for (size_t i = 0; i < n; ++i) {
    const double d[3] = {double(world[3 * i]) - cam.translation[0],
                         double(world[3 * i + 1]) - cam.translation[1],
                         double(world[3 * i + 2]) - cam.translation[2]};
    // R^T d: column k of R dotted with d.
    for (int k = 0; k < 3; ++k)
      camera[3 * i + k] = float(r[0][k] * d[0] + r[1][k] * d[1] + r[2][k] * d[2]);
  }
}

void camera_to_world(const Camera& cam, const float* camera, float* world, size_t n) {
  const Mat3 r = rotation_of(cam.orientation);
  for (size_t i = 0; i < n; ++i) {
    const double p[3] = {camera[3 * i], camera[3 * i + 1], camera[3 * i + 2]};
    for (int k = 0; k < 3; ++k)
      world[3 * i + k] =
          float(r[k][0] * p[0] + r[k][1] * p[1] + r[k][2] * p[2] + cam.translation[k]);
  }
}

std::array<float, 9> normalized_intrinsics(const Camera& cam) {
  LIFTKIT_ASSERT(cam.res_w > 0 && cam.res_h > 0, "camera " + cam.id + " has no image size");
  const float w = static_cast<float>(cam.res_w);
  float c[2] = {cam.center[0], cam.center[1]};
  normalize_screen_coordinates(c, 1, cam.res_w, cam.res_h);
  return {cam.focal_length[0] / w * 2.0f, cam.focal_length[1] / w * 2.0f, c[0], c[1],
          cam.radial_distortion[0], cam.radial_distortion[1], cam.radial_distortion[2],
          cam.tangential_distortion[0], cam.tangential_distortion[1]};
}

void project_to_pixels(const Camera& cam, const float* camera, float* pixels, size_t n) {
  const double k1 = cam.radial_distortion[0], k2 = cam.radial_distortion[1],
               k3 = cam.radial_distortion[2];
  const double p1 = cam.tangential_distortion[0], p2 = cam.tangential_distortion[1];
  for (size_t i = 0; i < n; ++i) {
    const double z = camera[3 * i + 2];
    LIFTKIT_ASSERT(z > 0.0, "project_to_pixels: point " + std::to_string(i) + " of camera " +
                                cam.id + " has depth Z = " + std::to_string(z) +
                                " m; expected Z > 0");
    const double x = camera[3 * i] / z, y = camera[3 * i + 1] / z;
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    // Tangential term as VideoPose3D's project_to_2d writes Human3.6M's MATLAB formula for
    // its stored (p1, p2): p1 pairs with x, p2 with y. (VideoPose3D also clamps x and y to
    // [-1, 1]; that only matters beyond 45 degrees off-axis, far outside the image.)
    const double tan = p1 * x + p2 * y;
    const double xd = x * (radial + tan) + p1 * r2;
    const double yd = y * (radial + tan) + p2 * r2;
    pixels[2 * i] = float(cam.focal_length[0] * xd + cam.center[0]);
    pixels[2 * i + 1] = float(cam.focal_length[1] * yd + cam.center[1]);
  }
}

void normalize_screen_coordinates(float* xy, size_t n, int w, int h) {
  LIFTKIT_ASSERT(w > 0 && h > 0, "image size must be positive, got " + std::to_string(w) + " x " +
                                     std::to_string(h));
  const double aspect = double(h) / w;
  for (size_t i = 0; i < n; ++i) {
    xy[2 * i] = float(xy[2 * i] / double(w) * 2.0 - 1.0);
    xy[2 * i + 1] = float(xy[2 * i + 1] / double(w) * 2.0 - aspect);
  }
}

void image_coordinates(float* xy, size_t n, int w, int h) {
  LIFTKIT_ASSERT(w > 0 && h > 0, "image size must be positive, got " + std::to_string(w) + " x " +
                                     std::to_string(h));
  const double aspect = double(h) / w;
  for (size_t i = 0; i < n; ++i) {
    xy[2 * i] = float((xy[2 * i] + 1.0) * w / 2.0);
    xy[2 * i + 1] = float((xy[2 * i + 1] + aspect) * w / 2.0);
  }
}

}  // namespace liftkit::data
