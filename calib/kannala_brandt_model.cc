#include "calib/kannala_brandt_model.h"

#include <algorithm>
#include <numbers>

namespace excaview::calib {
namespace {

// d theta_d / d theta.
double DistortThetaSlope(const std::array<double, 4>& k, double theta) {
  const double t2 = theta * theta;
  return 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
}

}  // namespace

Eigen::Vector3d KannalaBrandtModel::CamFromImg(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx) / fx;
  const double yd = (pixel.y() - cy) / fy;
  const double theta_d = std::hypot(xd, yd);
  if (theta_d < 1e-300) return Eigen::Vector3d::UnitZ();

  // Newton from theta = theta_d (exact without distortion), kept inside a bracket [lo, hi] of
  // the root on the first rising branch: lo has f < 0 on that branch, hi has f > 0 or lies past
  // the branch's end (slope <= 0). A step that leaves the bracket becomes a bisection, so a pixel
  // beyond the branch's maximum converges to that maximum.
  double lo = 0.0;
  double hi = std::numbers::pi;
  double theta = std::min(theta_d, hi);
  for (int iteration = 0; iteration < 200; ++iteration) {
    const double f = DistortTheta(theta) - theta_d;
    const double slope = DistortThetaSlope(k, theta);
    if (slope > 0.0 && f == 0.0) break;
    (slope > 0.0 && f < 0.0 ? lo : hi) = theta;
    double next = slope > 0.0 ? theta - f / slope : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    const double step = std::abs(next - theta);
    theta = next;
    if (step <= 1e-15 * theta || hi - lo <= 1e-15 * hi) break;
  }
  // sin(theta) / theta_d -> 1 near the axis, so the ray stays accurate for tiny radii.
  const double scale = std::sin(theta) / theta_d;
  return {xd * scale, yd * scale, std::cos(theta)};
}

void KannalaBrandtModel::DeriveMaxIncidence() {
  const double theta_d_in_image = std::min(std::min(cx, width - cx) / fx,
                                           std::min(cy, height - cy) / fy);
  if (!(theta_d_in_image > 0.0)) {
    max_incidence_rad = 0.0;
    return;
  }
  // First stop of growth: scan in small steps, then bisect the slope's sign change.
  constexpr double kStep = 1e-3;
  const int steps = static_cast<int>(std::ceil(std::numbers::pi / kStep));
  double monotonic_end = std::numbers::pi;
  for (int i = 1; i <= steps; ++i) {
    const double t = std::min(i * kStep, std::numbers::pi);
    if (DistortThetaSlope(k, t) <= 0.0) {
      double good = (i - 1) * kStep;
      double bad = t;
      while (bad - good > 1e-13) {
        const double mid = 0.5 * (good + bad);
        (DistortThetaSlope(k, mid) > 0.0 ? good : bad) = mid;
      }
      monotonic_end = good;
      break;
    }
  }
  if (DistortTheta(monotonic_end) <= theta_d_in_image) {
    max_incidence_rad = monotonic_end;
    return;
  }
  // DistortTheta is increasing on [0, monotonic_end]: bisect for the image border.
  double lo = 0.0;
  double hi = monotonic_end;
  while (hi - lo > 1e-13) {
    const double mid = 0.5 * (lo + hi);
    (DistortTheta(mid) <= theta_d_in_image ? lo : hi) = mid;
  }
  max_incidence_rad = lo;
}

}  // namespace excaview::calib
