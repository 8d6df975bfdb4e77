#include "scene/virtual_camera.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "calib/rigid.h"

namespace excaview::scene {

absl::Status VirtualCamera::Validate() const {
  if (width < 1 || height < 1 || width > kMaxViewSize || height > kMaxViewSize) {
    return absl::InvalidArgumentError(absl::StrCat("view size ", width, "x", height,
                                                   " outside 1x1 .. ", kMaxViewSize, "x", kMaxViewSize));
  }
  if (projection == Projection::kPinhole && !(horizontal_fov_deg > 1.0 && horizontal_fov_deg < 170.0)) {
    return absl::InvalidArgumentError(absl::StrCat("field of view must be in (1, 170) degrees, got ", horizontal_fov_deg));
  }
  if (projection == Projection::kOrthographic && !(metres_per_pixel > 0.0 && metres_per_pixel < 10.0)) {
    return absl::InvalidArgumentError(absl::StrCat("orthographic scale must be in (0, 10) m/px, got ", metres_per_pixel));
  }
  return absl::OkStatus();
}

double VirtualCamera::FocalPx() const {
  return 0.5 * width / std::tan(0.5 * horizontal_fov_deg * M_PI / 180.0);
}

void VirtualCamera::RayInView(double u, double v, Eigen::Vector3d* origin, Eigen::Vector3d* direction) const {
  const double x = u - 0.5 * width;
  const double y = v - 0.5 * height;
  if (projection == Projection::kPinhole) {
    *origin = Eigen::Vector3d::Zero();
    *direction = Eigen::Vector3d(x, y, FocalPx()).normalized();
  } else {
    *origin = Eigen::Vector3d(x * metres_per_pixel, y * metres_per_pixel, 0.0);
    *direction = Eigen::Vector3d::UnitZ();
  }
}

Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-9) x = z.cross(Eigen::Vector3d::UnitX());  // looking straight along `up`
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear().col(0) = x;
  t.linear().col(1) = y;
  t.linear().col(2) = z;
  t.translation() = eye;
  return t;
}

Eigen::Isometry3d OpticalFromBodyPose(const Eigen::Vector3d& xyz, const Eigen::Vector3d& rpy) {
  const Eigen::Isometry3d parent_from_body = calib::IsometryFromXyzRpy(xyz, rpy);
  Eigen::Isometry3d body_from_optical = Eigen::Isometry3d::Identity();
  // Optical x (right) = -body y, optical y (down) = -body z, optical z = body x.
  body_from_optical.linear() << 0, 0, 1,
                               -1, 0, 0,
                                0, -1, 0;
  return parent_from_body * body_from_optical;
}

std::vector<std::string> ViewPresetNames() {
  return {"birdseye", "rear", "left", "right", "front-high", "operator"};
}

absl::StatusOr<VirtualCamera> ViewPreset(std::string_view name, int width, int height, double metres_per_pixel) {
  VirtualCamera cam;
  cam.width = width;
  cam.height = height;
  cam.frame = ViewFrame::kUpper;
  if (name == "birdseye") {
    cam.projection = Projection::kOrthographic;
    cam.metres_per_pixel = metres_per_pixel;
    // Looking straight down from inside the dome (below its apex, above the raised boom);
    // image right = machine right (-y), image down = machine back (-x).
    cam.parent_from_view = Eigen::Isometry3d::Identity();
    cam.parent_from_view.linear() << 0, -1, 0,
                                    -1, 0, 0,
                                     0, 0, -1;
    cam.parent_from_view.translation() = Eigen::Vector3d(0, 0, 12);
  } else if (name == "rear") {
    cam.horizontal_fov_deg = 80;
    cam.parent_from_view = LookAt({-13, 0, 7}, {3, 0, 0});
  } else if (name == "left") {
    cam.horizontal_fov_deg = 80;
    cam.parent_from_view = LookAt({1, 13, 7}, {1, 0, 0});
  } else if (name == "right") {
    cam.horizontal_fov_deg = 80;
    cam.parent_from_view = LookAt({1, -13, 7}, {1, 0, 0});
  } else if (name == "front-high") {
    cam.horizontal_fov_deg = 80;
    cam.parent_from_view = LookAt({14, -3, 10}, {2, 0, 0});
  } else if (name == "operator") {
    cam.horizontal_fov_deg = 100;
    cam.parent_from_view = LookAt({0.6, 0.9, 3.0}, {8, 0.5, 0.0});
  } else {
    return absl::InvalidArgumentError(absl::StrCat("unknown view preset '", std::string(name), "' (",
                                                   absl::StrJoin(ViewPresetNames(), ", "), ")"));
  }
  if (auto s = cam.Validate(); !s.ok()) return s;
  return cam;
}

}  // namespace excaview::scene
