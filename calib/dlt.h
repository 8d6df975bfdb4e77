// The direct linear transform (DLT): the 3x4 projection matrix of a perspective camera from
// 3D-2D point pairs, and its decomposition into intrinsics and pose.
//
// What this module promises:
//  - SolveDlt returns P with pixel ~ P * (X, Y, Z, 1), scaled so that the first three entries
//    of its last row have unit norm and every fitted point has positive depth; with that scale,
//    (P * X)(2) is the point's distance in front of the camera along the optical axis.
//  - Pixels are in whatever convention the caller gives them; P reproduces that convention. The
//    project's own is (u, v) = (column, row) with pixel centres at +0.5 (calib/camera_model.h).
//  - Input that cannot determine P is an InvalidArgument error, never a least-squares answer
//    that only looks like one: fewer than 6 pairs, non-finite numbers, world points that are
//    coincident, collinear or coplanar, any other rank-deficient system, a system that two
//    different P fit about equally well (nearly coplanar points for the pixel noise), or pairs
//    that put some points behind the fitted camera.
//  - The model is an ideal pinhole: lens distortion is not modelled and shows up in rms_px.
#pragma once

#include <filesystem>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/statusor.h"

namespace excaview::calib {

using ProjectionMatrix = Eigen::Matrix<double, 3, 4>;

struct DltResult {
  ProjectionMatrix P;
  // Root mean square over the points of the Euclidean distance between each pixel and its
  // reprojection, pixels. (With isotropic noise of sigma per coordinate this tends to
  // sigma * sqrt(2) for many points.)
  double rms_px = 0.0;
  double max_px = 0.0;
  int points = 0;
};

// At least 6 pairs (11 unknowns, 2 equations a pair). Both point sets are Hartley-normalised
// before the solve and P is transformed back afterwards.
absl::StatusOr<DltResult> SolveDlt(const std::vector<Eigen::Vector3d>& world,
                                   const std::vector<Eigen::Vector2d>& pixels);

// The pixel distance between `pixel` and the projection of `world`; infinite for a point on
// the camera's principal plane.
double ReprojectionErrorPx(const ProjectionMatrix& P, const Eigen::Vector3d& world,
                           const Eigen::Vector2d& pixel);

// P = K [R | t] with K upper triangular, positive diagonal and K(2, 2) = 1 (K(0, 1) is the
// skew, zero for a real sensor up to noise), R a rotation: cam_from_world maps world points
// into the camera frame (x right, y down, z forward when the pixels follow the project's
// convention).
struct PinholeDecomposition {
  Eigen::Matrix3d K;
  Eigen::Isometry3d cam_from_world;
};

// Expects P oriented as SolveDlt returns it (points in front at positive depth); any positive
// scale is fine. An error if the left 3x3 block is singular (no finite camera centre) or has a
// negative determinant: then P maps a mirrored world, which a lens cannot do, and the usual
// cause is a left-handed world frame or u and v swapped.
absl::StatusOr<PinholeDecomposition> DecomposeProjection(const ProjectionMatrix& P);

// One row of a point-pair file; `line` is its 1-based line number, for messages.
struct PointPair {
  Eigen::Vector3d world;
  Eigen::Vector2d pixel;
  int line = 0;
};

// A CSV file whose first line (after blank lines and '#' comments) is the header `X,Y,Z,u,v`
// and whose other lines hold five finite numbers each. Errors name the file and, for bad
// content, the line. The number of pairs is not checked here; SolveDlt does that.
absl::StatusOr<std::vector<PointPair>> ReadPointPairsCsv(const std::filesystem::path& path);

}  // namespace excaview::calib
