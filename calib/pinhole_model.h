// Ideal pinhole camera (no distortion): virtual views and rectified RGB-D sensors.
#pragma once

#include <cmath>

#include <Eigen/Core>

namespace excaview::calib {

// Parameters: fx, fy (pixels), cx, cy (pixels, in the project's convention where the image's
// top-left corner is (0, 0) and pixel centres are at +0.5).
struct PinholeModel {
  double fx = 1.0;
  double fy = 1.0;
  double cx = 0.0;
  double cy = 0.0;
  int width = 0;
  int height = 0;

  // A pinhole with the given horizontal field of view (degrees, in (0, 180)), square pixels,
  // principal point at the image centre.
  static PinholeModel FromFov(int width, int height, double horizontal_fov_deg);

  bool ImgFromCam(const Eigen::Vector3d& p, Eigen::Vector2d* pixel) const {
    if (p.z() <= 1e-12) return false;
    const double inv_z = 1.0 / p.z();
    *pixel = {fx * p.x() * inv_z + cx, fy * p.y() * inv_z + cy};
    return true;
  }
  Eigen::Vector3d CamFromImg(const Eigen::Vector2d& pixel) const {
    return Eigen::Vector3d((pixel.x() - cx) / fx, (pixel.y() - cy) / fy, 1.0).normalized();
  }
  // The angle between the optical axis and the ray through the farthest image corner.
  double MaxIncidenceRad() const;
};

}  // namespace excaview::calib
