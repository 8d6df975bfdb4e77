// Synthetic checkerboard photographs through a known fisheye, the ground truth for intrinsic
// calibration (excaview-calib intrinsics).
//
// What this module promises:
//  - CheckerboardTarget describes a printed checkerboard by its inner corners (the points a
//    detector finds), its square side and a white margin; CheckerboardCornersOnBoard lists those
//    corners in OpenCV's order (row by row from the first inner corner, `inner_cols` per row).
//  - The board frame: origin at the first inner corner, x along a row of corners, y down the
//    printed board to the next row, z = x cross y (into the printed face). These are the object
//    points cv::findChessboardCorners' corners pair with.
//  - RenderCheckerboard images the board through a Kannala-Brandt model: per pixel the model's
//    ray through the pixel centre (CamFromImg) meets the board's plane, and the pattern is
//    averaged exactly over a box about as large as the pixel's footprint on the board
//    (sim/planar_texture.h), so edges are anti-aliased the way a camera's pixel integrates light
//    and, the box being centred on the true ray, corners are not displaced by the filter.
//    Pixels whose ray misses the board (or meets its plane behind the camera) get the
//    background. The result is CV_8UC1. No allocation per pixel: two image-sized buffers a call.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "calib/kannala_brandt_model.h"
#include "sim/planar_texture.h"

namespace excaview::sim {

struct CheckerboardTarget {
  int inner_cols = 9;     // inner corners along x (squares per row: inner_cols + 1)
  int inner_rows = 6;     // inner corners along y
  double square_m = 0.05;
  int margin_squares = 1;  // white border around the squares, in squares
};

// Row-major: corner (col c, row r) is element r * inner_cols + c, at (c, r, 0) * square_m.
std::vector<Eigen::Vector3d> CheckerboardCornersOnBoard(const CheckerboardTarget& target);

// One texel per square; the printed top-left square (at the board frame's (-1, -1) square) is
// black. White is 1, black 0.
PlanarTexture CheckerboardTexture(const CheckerboardTarget& target);

// A pose that shows the board's centre `off_axis_rad` from the optical axis, towards
// `azimuth_rad` in the image (0: right, pi/2: down), at `distance_m`, its face first turned to
// the camera, then rolled by `roll_rad` about its normal and tilted by `tilt_rad` about its x.
Eigen::Isometry3d CheckerboardPoseInView(const CheckerboardTarget& target, double off_axis_rad, double azimuth_rad,
                                         double distance_m, double tilt_rad, double roll_rad);

struct CheckerboardShading {
  double white = 0.85;  // grey levels 0..1 of the paper, the ink and whatever is behind the board
  double black = 0.1;
  double background = 0.45;
};

cv::Mat RenderCheckerboard(const calib::KannalaBrandtModel& model, const CheckerboardTarget& target,
                           const Eigen::Isometry3d& cam_from_board, const CheckerboardShading& shading = {});

}  // namespace excaview::sim
