#include "calib/rigid.h"

#include <cmath>

namespace excaview::calib {

Eigen::Vector3d RpyFromRotation(const Eigen::Matrix3d& rotation) {
  const Eigen::Matrix3d& r = rotation;
  // R = Rz(yaw) Ry(pitch) Rx(roll): the first column is (cy cp, sy cp, -sp) and the last row is
  // (-sp, cp sr, cp cr). hypot keeps pitch accurate near +-90 degrees, where asin would not.
  const double cos_pitch = std::hypot(r(0, 0), r(1, 0));
  const double pitch = std::atan2(-r(2, 0), cos_pitch);
  if (cos_pitch < 1e-10) {
    // Gimbal lock: only roll -+ yaw is defined. Put it all in yaw; then r(0, 1) = -sin(yaw) and
    // r(1, 1) = cos(yaw) for either sign of pitch.
    return {0.0, pitch, std::atan2(-r(0, 1), r(1, 1))};
  }
  return {std::atan2(r(2, 1), r(2, 2)), pitch, std::atan2(r(1, 0), r(0, 0))};
}

}  // namespace excaview::calib
