// OpenCV's fisheye model (Kannala-Brandt, cv::fisheye), for interop with OpenCV calibrations.
//
// Parameter order as OpenCV: camera matrix fx, fy, cx, cy (OpenCV pixel convention: centre of
// the first pixel at 0; converted here by +0.5), distortion k1..k4:
//   theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),
// where theta is the incidence angle from the optical axis. Unlike cv::fisheye this
// implementation takes theta = atan2(|xy|, z), so points beyond 90 degrees project as well
// (needed for lenses wider than 180 degrees); for z > 0 both agree.
#pragma once

#include <array>
#include <cmath>

#include <Eigen/Core>

namespace excaview::calib {

struct KannalaBrandtModel {
  double fx = 1.0;
  double fy = 1.0;
  double cx = 0.0;  // project convention (OpenCV cx + 0.5)
  double cy = 0.0;  // project convention (OpenCV cy + 0.5)
  std::array<double, 4> k = {0.0, 0.0, 0.0, 0.0};
  int width = 0;
  int height = 0;
  // Half field of view (radians), set by DeriveMaxIncidence() or by the caller.
  double max_incidence_rad = 0.0;

  double DistortTheta(double theta) const {
    const double t2 = theta * theta;
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
  }

  bool ImgFromCam(const Eigen::Vector3d& p, Eigen::Vector2d* pixel) const {
    const double r = std::sqrt(p.x() * p.x() + p.y() * p.y());
    const double theta = std::atan2(r, p.z());
    if (theta > max_incidence_rad) return false;
    if (r < 1e-15) {
      // On the axis; straight behind has no defined direction.
      if (p.z() <= 0.0) return false;
      *pixel = {cx, cy};
      return true;
    }
    const double scale = DistortTheta(theta) / r;
    *pixel = {fx * p.x() * scale + cx, fy * p.y() * scale + cy};
    return true;
  }

  // Inverts DistortTheta by safeguarded Newton on [0, pi]. Exact wherever DistortTheta is
  // increasing, also outside max_incidence_rad (image corners). A pixel farther out than the
  // image of DistortTheta's first maximum has no ray; it gets the ray at that maximum.
  Eigen::Vector3d CamFromImg(const Eigen::Vector2d& pixel) const;
  double MaxIncidenceRad() const { return max_incidence_rad; }
  // Sets max_incidence_rad to the smaller of
  //  - the first theta in (0, pi] where DistortTheta stops increasing (pi if it never does);
  //  - the theta whose image (an ellipse fx*theta_d by fy*theta_d about (cx, cy)) still fits
  //    inside the image rectangle, i.e. theta_d <= min(cx, width - cx) / fx and
  //    <= min(cy, height - cy) / fy (the inscribed circle for fx = fy).
  // So every ray within max_incidence_rad has exactly one pixel, inside the image; image corners
  // beyond that ellipse count as out of view. 0 if the centre is not inside the image.
  void DeriveMaxIncidence();
};

}  // namespace excaview::calib
