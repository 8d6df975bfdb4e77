// The viewpoint excaview-bench's moving viewers circle on, shared with the microbenchmark
// that renders what they see (BM_RenderHarnessView1280x720), so that the two stay one view.
#pragma once

#include <cmath>

namespace excaview::bench {

// A pinhole 13 m from the swing axis and 6 m up, looking at the machine (1 m up on the axis)
// with a 70 degree horizontal field, at `angle_rad` around the axis in the base frame (pi:
// behind the machine, on -x). Position in metres, roll / pitch / yaw in radians as
// scene::OpticalFromBodyPose and the API's ViewPose take them.
struct HarnessViewpoint {
  static constexpr double kRadiusM = 13.0, kHeightM = 6.0, kHorizontalFovDeg = 70.0;
  double x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad;
};

inline HarnessViewpoint HarnessViewpointAt(double angle_rad) {
  constexpr double r = HarnessViewpoint::kRadiusM, h = HarnessViewpoint::kHeightM;
  return {r * std::cos(angle_rad), r * std::sin(angle_rad), h, 0.0, std::atan2(h - 1.0, r),
          angle_rad + M_PI /* towards the swing axis */};
}

}  // namespace excaview::bench
