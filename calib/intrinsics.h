// Fisheye intrinsics (OpenCV's fisheye model, Kannala-Brandt: calib/kannala_brandt_model.h) from
// photographs of a flat checkerboard.
//
// What this module promises:
//  - DetectCheckerboard finds a board's inner corners in an 8-bit image (grey or RGB) and
//    returns them to sub-pixel accuracy in the project's pixel convention (pixel centres at
//    +0.5, calib/camera_model.h), row by row as cv::findChessboardCorners orders them; an empty
//    list when the board (with exactly these inner-corner counts) is not in the image.
//  - CalibrateFisheyeIntrinsics runs cv::fisheye::calibrate on the views whose board was found,
//    measures every view's reprojection error with the project's own model, and rejects
//    outlier views by one rule (kept in IntrinsicsOptions, docs/CALIBRATION.md "intrinsics"):
//    a view whose rms exceeds max(outlier_floor_px, outlier_factor x the median view rms) is
//    dropped and the rest calibrated again, until no view exceeds it (at most max_rounds
//    rounds). Fewer than min_views usable views, before or after rejection, is an error naming
//    each view left out and why.
//  The result is written with WriteOpenCvFisheyeYaml (calib/calib_io.h).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "calib/kannala_brandt_model.h"

namespace excaview::calib {

struct CheckerboardSpec {
  int inner_cols = 0;  // inner corners per row (squares per row - 1)
  int inner_rows = 0;  // rows of inner corners
  double square_m = 0.0;
};

// Errors (InvalidArgument): a board of fewer than 3 x 2 inner corners, equal counts (a square
// board's corners can be found turned by 90 degrees, which mirrors the object points), a square
// side that is not positive.
absl::Status ValidateCheckerboard(const CheckerboardSpec& board);

// Board frame points of the inner corners, in DetectCheckerboard's order: corner (c, r) at
// (c, r, 0) * square_m.
std::vector<Eigen::Vector3d> CheckerboardObjectPoints(const CheckerboardSpec& board);

// An empty list when the board is not found. Errors: an image that is not 8-bit grey or RGB.
absl::StatusOr<std::vector<Eigen::Vector2d>> DetectCheckerboard(const cv::Mat& image, const CheckerboardSpec& board);

struct IntrinsicsView {
  std::string name;                      // the image, for messages and the report
  std::vector<Eigen::Vector2d> corners;  // DetectCheckerboard's; empty: the board was not found
};

struct IntrinsicsOptions {
  int min_views = 5;
  double outlier_floor_px = 1.0;
  double outlier_factor = 3.0;
  int max_rounds = 3;
};

struct IntrinsicsViewResult {
  std::string name;
  bool used = false;
  // Why not used: "no 9x6 checkerboard found" or "outlier: rms 4.2 px > 1 px (round 1)".
  std::string skipped;
  double rms_px = 0.0;  // used: with the final model; rejected: in the round it was rejected
  double max_px = 0.0;
  int rejected_in_round = 0;  // 0 unless rejected as an outlier
};

struct IntrinsicsResult {
  KannalaBrandtModel model;  // project pixel convention; max_incidence_rad derived
  double rms_px = 0.0;       // over every corner of every used view
  double max_px = 0.0;
  int views_used = 0;
  int corners = 0;
  int rounds = 0;            // calibrations run (1 when nothing was rejected)
  std::vector<IntrinsicsViewResult> views;  // in input order
  std::vector<std::string> warnings;
};

// `width` x `height` is the images' size (all of them). Errors (InvalidArgument): the board's,
// too few usable views, a view whose corner count is not the board's, and a calibration that
// OpenCV cannot complete (its message).
absl::StatusOr<IntrinsicsResult> CalibrateFisheyeIntrinsics(const CheckerboardSpec& board, int width, int height,
                                                            const std::vector<IntrinsicsView>& views,
                                                            const IntrinsicsOptions& options = {});

}  // namespace excaview::calib
