// The pose of a calibrated camera from known 3D points and their pixels (exterior orientation),
// for any camera model, fisheyes wider than 180 degrees included.
//
// What this module promises:
//  - SolveCameraPose returns `world_from_cam` (camera frame x right, y down, z forward) that
//    minimises the reprojection error in pixels, with a residual report. The points are
//    typically marks on the ground (z = 0), hence the name, but any point set that determines a
//    pose works: coplanar or not.
//  - Pixels are taken as bearings through CameraModel::CamFromImg, so a point 100 degrees off
//    the optical axis is as good as one on it. The start is linear on those bearings (no
//    undistortion to a pinhole image, which cannot hold points at or beyond 90 degrees).
//  - Input that cannot determine a pose is an InvalidArgument error: fewer than 4 points,
//    non-finite numbers, pixels outside the image, world points that are coincident or
//    collinear, and linear systems without a unique solution.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/statusor.h"
#include "calib/camera_model.h"

namespace excaview::calib {

struct CameraPoseResult {
  Eigen::Isometry3d world_from_cam = Eigen::Isometry3d::Identity();
  // Root mean square and maximum over the points of the distance between each pixel and the
  // projection of its world point, pixels. A point the solved camera cannot image (outside
  // the model's field of view) counts as infinitely far: such a point is an outlier.
  double rms_px = 0.0;
  double max_px = 0.0;
  // The same as angles between each pixel's ray and the direction to its world point, degrees.
  double rms_deg = 0.0;
  double max_deg = 0.0;
  int points = 0;
  // Per point, in input order: reprojection error in pixels (infinite: not imaged).
  std::vector<double> residuals_px;
};

// At least 4 points (6 when they do not lie on one plane). `world` in any right-handed frame
// and unit (metres for a rig), `pixels` in the project's convention (calib/camera_model.h).
absl::StatusOr<CameraPoseResult> SolveCameraPose(const CameraModel& model,
                                                 const std::vector<Eigen::Vector3d>& world,
                                                 const std::vector<Eigen::Vector2d>& pixels);

}  // namespace excaview::calib
