#include "calib/pinhole_model.h"

#include <algorithm>
#include <numbers>

namespace excaview::calib {

PinholeModel PinholeModel::FromFov(int width, int height, double horizontal_fov_deg) {
  const double half_fov = 0.5 * horizontal_fov_deg * std::numbers::pi / 180.0;
  PinholeModel model;
  model.width = width;
  model.height = height;
  model.fx = 0.5 * width / std::tan(half_fov);
  model.fy = model.fx;
  model.cx = 0.5 * width;
  model.cy = 0.5 * height;
  return model;
}

double PinholeModel::MaxIncidenceRad() const {
  // The farthest corner in normalised image coordinates has the largest angle off the axis.
  const double dx = std::max(cx, width - cx) / fx;
  const double dy = std::max(cy, height - cy) / fy;
  return std::atan(std::hypot(dx, dy));
}

}  // namespace excaview::calib
