// Camera geometry in Human3.6M's conventions: world <-> camera frames, projection with
// radial and tangential distortion, and normalised screen coordinates.
// Points are packed float triples / pairs; `n` counts points.
#pragma once

#include <array>
#include <cstddef>

#include "data/dataset.h"

namespace liftkit::data {

// world [n,3] metres -> camera frame [n,3] metres: R^T (X - t), R from cam.orientation.
void world_to_camera(const Camera& cam, const float* world, float* camera, size_t n);
// camera frame [n,3] -> world [n,3]: R X + t.
void camera_to_world(const Camera& cam, const float* camera, float* world, size_t n);

// camera frame [n,3] -> pixels [n,2], with Human3.6M's distortion model
// as VideoPose3D's project_to_2d, in pixels (x = X/Z; r2 = |x|^2;
// radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3; tan = p1 x + p2 y; x' = x (radial + tan) + [p1, p2] r2;
// pixel = f x' + c). Requires Z > 0.
void project_to_pixels(const Camera& cam, const float* camera, float* pixels, size_t n);

// The camera's intrinsics in normalised screen units, as VideoPose3D's projection takes
// them: [fx, fy, cx, cy, k1, k2, k3, p1, p2] with f = f_px / w * 2 and c normalised as a
// point (normalize_screen_coordinates). Projecting with these gives normalised coordinates.
std::array<float, 9> normalized_intrinsics(const Camera& cam);

// pixels [n,2] -> normalised screen coordinates: x / w * 2 - [1, h / w]; in place.
// The image's x maps to [-1, 1]; y keeps the aspect ratio.
void normalize_screen_coordinates(float* xy, size_t n, int w, int h);
// Inverse of normalize_screen_coordinates; in place.
void image_coordinates(float* xy, size_t n, int w, int h);

}  // namespace liftkit::data
