#include "calib/intrinsics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "calib/camera_model.h"
#include "calib/ground_pose.h"

namespace excaview::calib {
namespace {

std::string BoardName(const CheckerboardSpec& board) { return absl::StrCat(board.inner_cols, "x", board.inner_rows); }

double Median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

// cv::fisheye::calibrate on the given views. OpenCV's pixels put the first pixel's centre at 0.
absl::StatusOr<KannalaBrandtModel> RunOpenCv(const CheckerboardSpec& board, int width, int height,
                                      const std::vector<IntrinsicsView>& views, const std::vector<int>& active) {
  std::vector<cv::Point3d> object;
  for (const Eigen::Vector3d& p : CheckerboardObjectPoints(board)) object.emplace_back(p.x(), p.y(), p.z());
  std::vector<std::vector<cv::Point3d>> object_points(active.size(), object);
  std::vector<std::vector<cv::Point2d>> image_points;
  for (int i : active) {
    std::vector<cv::Point2d>& pixels = image_points.emplace_back();
    for (const Eigen::Vector2d& c : views[i].corners) pixels.emplace_back(c.x() - 0.5, c.y() - 0.5);
  }
  cv::Matx33d k = cv::Matx33d::eye();
  cv::Vec4d d;
  std::vector<cv::Vec3d> rvecs, tvecs;
  // CALIB_RECOMPUTE_EXTRINSIC: the board poses are re-solved after every step of the intrinsics;
  // without it OpenCV's initial poses (from an undistorted homography) stay fixed and views far
  // off the axis pull the fit away. CALIB_FIX_SKEW: the project's model has no skew.
  // CALIB_CHECK_COND is left out: it throws for views near the image border, the ones that
  // determine the distortion; bad views are caught by the outlier rule instead.
  const int flags = cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC | cv::fisheye::CALIB_FIX_SKEW;
  try {
    cv::fisheye::calibrate(object_points, image_points, cv::Size(width, height), k, d, rvecs, tvecs, flags,
                           cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-12));
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("OpenCV's fisheye calibration failed on ", active.size(), " views: ", e.what()));
  }
  KannalaBrandtModel m;
  m.fx = k(0, 0);
  m.fy = k(1, 1);
  m.cx = k(0, 2) + 0.5;
  m.cy = k(1, 2) + 0.5;
  m.k = {d[0], d[1], d[2], d[3]};
  m.width = width;
  m.height = height;
  const bool finite = std::isfinite(m.fx) && std::isfinite(m.fy) && std::isfinite(m.cx) && std::isfinite(m.cy) &&
                      std::all_of(m.k.begin(), m.k.end(), [](double v) { return std::isfinite(v); });
  if (!finite || !(m.fx > 0.0 && m.fy > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("OpenCV's fisheye calibration on ", active.size(),
                                                   " views did not converge (fx ", m.fx, ", fy ", m.fy, ")"));
  }
  m.DeriveMaxIncidence();
  return m;
}

struct ViewError {
  double rms_px = std::numeric_limits<double>::infinity();
  double max_px = std::numeric_limits<double>::infinity();
  double sum_squares = std::numeric_limits<double>::infinity();
};

// The view's own best pose under the model (SolveCameraPose: bearing vectors, no pinhole plane)
// rather than OpenCV's: OpenCV starts each board pose from a homography of undistorted points,
// which fails for a view that fits the model badly, and a wrong pose would make its rms
// measure the pose instead of the fit.
ViewError Reprojection(const KannalaBrandtModel& model, const std::vector<Eigen::Vector3d>& object,
                       const std::vector<Eigen::Vector2d>& corners) {
  ViewError e;
  auto pose = SolveCameraPose(CameraModel(model), object, corners);
  if (!pose.ok() || !std::isfinite(pose->rms_px)) return e;
  e.rms_px = pose->rms_px;
  e.max_px = pose->max_px;
  e.sum_squares = pose->rms_px * pose->rms_px * pose->points;
  return e;
}

}  // namespace

absl::Status ValidateCheckerboard(const CheckerboardSpec& board) {
  if (board.inner_cols < 2 || board.inner_rows < 2 || board.inner_cols * board.inner_rows < 6) {
    return absl::InvalidArgumentError(absl::StrCat("a checkerboard needs at least 3x2 inner corners, got ",
                                                   BoardName(board)));
  }
  if (board.inner_cols == board.inner_rows) {
    return absl::InvalidArgumentError(absl::StrCat(
        "a square checkerboard (", BoardName(board),
        " inner corners) can be found turned by 90 degrees, which mirrors it; use one whose column and row "
        "counts differ (one even, one odd is best)"));
  }
  if (!(std::isfinite(board.square_m) && board.square_m > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("the square side must be a positive number of metres, got ",
                                                   board.square_m));
  }
  return absl::OkStatus();
}

std::vector<Eigen::Vector3d> CheckerboardObjectPoints(const CheckerboardSpec& board) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(static_cast<size_t>(board.inner_cols) * board.inner_rows);
  for (int r = 0; r < board.inner_rows; ++r) {
    for (int c = 0; c < board.inner_cols; ++c) points.emplace_back(c * board.square_m, r * board.square_m, 0.0);
  }
  return points;
}

absl::StatusOr<std::vector<Eigen::Vector2d>> DetectCheckerboard(const cv::Mat& image, const CheckerboardSpec& board) {
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    return absl::InvalidArgumentError("checkerboard detection needs an 8-bit grey or colour image");
  }
  cv::Mat grey;
  if (image.channels() == 3) cv::cvtColor(image, grey, cv::COLOR_RGB2GRAY);
  else grey = image;
  const cv::Size pattern(board.inner_cols, board.inner_rows);
  std::vector<cv::Point2f> corners;
  const bool found = cv::findChessboardCorners(
      grey, pattern, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
  if (!found) return std::vector<Eigen::Vector2d>{};
  // cornerSubPix's window must stay inside the squares around a corner: a fixed window that
  // suits a near board reaches the next corner of a far or foreshortened one.
  double spacing = INFINITY;
  for (int r = 0; r < board.inner_rows; ++r) {
    for (int c = 0; c < board.inner_cols; ++c) {
      const cv::Point2f& p = corners[r * board.inner_cols + c];
      if (c + 1 < board.inner_cols) spacing = std::min(spacing, cv::norm(p - corners[r * board.inner_cols + c + 1]));
      if (r + 1 < board.inner_rows) spacing = std::min(spacing, cv::norm(p - corners[(r + 1) * board.inner_cols + c]));
    }
  }
  const int half = std::clamp(static_cast<int>(0.4 * spacing), 2, 10);
  cv::cornerSubPix(grey, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::MAX_ITER | cv::TermCriteria::EPS, 50, 0.001));
  std::vector<Eigen::Vector2d> out;
  out.reserve(corners.size());
  // OpenCV puts the first pixel's centre at 0, the project at 0.5.
  for (const cv::Point2f& p : corners) out.emplace_back(p.x + 0.5, p.y + 0.5);
  return out;
}

absl::StatusOr<IntrinsicsResult> CalibrateFisheyeIntrinsics(const CheckerboardSpec& board, int width, int height,
                                                            const std::vector<IntrinsicsView>& views,
                                                            const IntrinsicsOptions& options) {
  if (absl::Status s = ValidateCheckerboard(board); !s.ok()) return s;
  if (width <= 0 || height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("the image size must be positive, got ", width, "x", height));
  }
  const size_t corner_count = static_cast<size_t>(board.inner_cols) * board.inner_rows;
  IntrinsicsResult result;
  std::vector<int> active;
  for (size_t i = 0; i < views.size(); ++i) {
    IntrinsicsViewResult& v = result.views.emplace_back();
    v.name = views[i].name;
    if (views[i].corners.empty()) {
      v.skipped = absl::StrCat("no ", BoardName(board), " checkerboard found");
      result.warnings.push_back(absl::StrCat(v.name, ": ", v.skipped, ", skipped"));
      continue;
    }
    if (views[i].corners.size() != corner_count) {
      return absl::InvalidArgumentError(absl::StrCat(v.name, ": ", views[i].corners.size(), " corners, the ",
                                                     BoardName(board), " board has ", corner_count));
    }
    for (const Eigen::Vector2d& c : views[i].corners) {
      if (!c.allFinite()) return absl::InvalidArgumentError(absl::StrCat(v.name, ": a corner is not finite"));
    }
    active.push_back(static_cast<int>(i));
  }
  const auto left_out = [&result]() {
    std::vector<std::string> reasons;
    for (const IntrinsicsViewResult& v : result.views) {
      if (!v.skipped.empty()) reasons.push_back(absl::StrCat(v.name, ": ", v.skipped));
    }
    return absl::StrJoin(reasons, "; ");
  };
  if (static_cast<int>(active.size()) < options.min_views) {
    return absl::InvalidArgumentError(absl::StrCat("only ", active.size(), " of the ", views.size(),
                                                   " views are usable, at least ", options.min_views, " are needed (",
                                                   left_out(), ")"));
  }

  const std::vector<Eigen::Vector3d> object = CheckerboardObjectPoints(board);
  KannalaBrandtModel model;
  std::vector<ViewError> errors;
  for (int round = 1;; ++round) {
    auto calibrated = RunOpenCv(board, width, height, views, active);
    if (!calibrated.ok()) return calibrated.status();
    model = *calibrated;
    result.rounds = round;
    errors.clear();
    std::vector<double> rms;
    for (size_t a = 0; a < active.size(); ++a) {
      errors.push_back(Reprojection(model, object, views[active[a]].corners));
      rms.push_back(errors.back().rms_px);
    }
    const double threshold = std::max(options.outlier_floor_px, options.outlier_factor * Median(rms));
    std::vector<size_t> outliers;
    for (size_t a = 0; a < active.size(); ++a) {
      if (!(errors[a].rms_px <= threshold)) outliers.push_back(a);
    }
    if (outliers.empty()) break;
    if (round == options.max_rounds) {
      result.warnings.push_back(absl::StrCat(outliers.size(), " views still fit worse than ",
                                             absl::StrFormat("%.3g", threshold), " px after ", round,
                                             " calibrations; kept"));
      break;
    }
    if (static_cast<int>(active.size() - outliers.size()) < options.min_views) {
      std::vector<std::string> names;
      for (size_t a : outliers) {
        names.push_back(absl::StrFormat("%s: rms %.3g px", views[active[a]].name, errors[a].rms_px));
      }
      return absl::InvalidArgumentError(absl::StrCat(
          "rejecting the ", outliers.size(), " views that fit worse than ", absl::StrFormat("%.3g", threshold),
          " px (", absl::StrJoin(names, "; "), ") would leave ", active.size() - outliers.size(),
          " views, at least ", options.min_views, " are needed"));
    }
    std::vector<int> kept;
    for (size_t a = 0, o = 0; a < active.size(); ++a) {
      if (o < outliers.size() && outliers[o] == a) {
        IntrinsicsViewResult& v = result.views[active[a]];
        v.rms_px = errors[a].rms_px;
        v.max_px = errors[a].max_px;
        v.rejected_in_round = round;
        v.skipped = absl::StrFormat("outlier: rms %.3g px > %.3g px (max(%g px, %g x median %.3g px), round %d)",
                                    v.rms_px, threshold, options.outlier_floor_px, options.outlier_factor,
                                    Median(rms), round);
        result.warnings.push_back(absl::StrCat(v.name, ": ", v.skipped, ", rejected"));
        ++o;
      } else {
        kept.push_back(active[a]);
      }
    }
    active = std::move(kept);
  }

  result.model = model;
  double sum_squares = 0.0;
  for (size_t a = 0; a < active.size(); ++a) {
    IntrinsicsViewResult& v = result.views[active[a]];
    v.used = true;
    v.rms_px = errors[a].rms_px;
    v.max_px = errors[a].max_px;
    sum_squares += errors[a].sum_squares;
    result.max_px = std::max(result.max_px, errors[a].max_px);
  }
  result.views_used = static_cast<int>(active.size());
  result.corners = static_cast<int>(active.size() * corner_count);
  result.rms_px = std::sqrt(sum_squares / result.corners);
  if (result.views_used < 10) {
    result.warnings.push_back(absl::StrCat("only ", result.views_used,
                                           " views used; 10 or more, spread over the whole image, are better"));
  }
  return result;
}

}  // namespace excaview::calib
