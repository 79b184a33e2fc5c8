// Levelling a camera-frame motion on the floor its feet touch (`liftkit infer --ground`,
// `liftkit bvh --ground`): in the wild the camera's tilt is unknown, so a trajectory in
// camera space walks up or down a slope. The floor is the plane fitted (least squares) to
// the lower foot of every frame; the motion is rotated so that the plane's normal is the
// camera's up (-y) and shifted so the plane passes through y = 0. Torch-free.
#pragma once

#include <Eigen/Core>
#include <string>

#include "data/array.h"

namespace liftkit::motion {

struct GroundReport {
  bool levelled = false;
  double tilt_deg = 0;        // angle between the fitted floor's normal and the camera's up
  double residual_mm = 0;     // RMS distance of the contact points from the plane
  std::string reason;         // why not levelled ("" when levelled)
};

// positions: [T, 17, 3] metres, Human3.6M joints, camera frame (x right, y down, z forward),
// absolute (pose + trajectory); levelled in place. Not levelled (positions untouched, the
// report says why) when the feet cover too little floor to define a plane (a motion in
// place: the contact points spread less than 0.3 m across), or the plane is tilted more
// than 45 degrees from the camera's up (more likely a fit to a wall or stairs).
GroundReport level_on_ground(data::FloatArray& positions);

// The line `infer` and `bvh` print: "ground: levelled (the floor was tilted 13.2 deg from the
// camera's up; contact points within 21 mm RMS)", "ground: not levelled: <reason>", or
// "ground: off (--ground off)" when `enabled` is false.
std::string describe_ground(const GroundReport& report, bool enabled);

}  // namespace liftkit::motion
