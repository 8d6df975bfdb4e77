#include "calib/ground_pose.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/SVD>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace excaview::calib {
namespace {

using Matrix3x4 = Eigen::Matrix<double, 3, 4>;

// Relative size of a singular value below which it counts as zero: far above rounding
// (1e-16) for systems of a few thousand rows, far below what any real configuration gives.
constexpr double kRankTolerance = 1e-9;
// Below this ratio of the smallest to the largest spread of the centred world points the
// linear start treats them as one plane. Only the start depends on it: the refinement uses
// the points as given, so 2 cm of relief over a 10 m field loses nothing.
constexpr double kPlanarRatio = 0.05;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

// The null vector of `a` (its right singular vector of the smallest singular value), or an
// error when a second one is about as small: then the points do not pin the pose down.
absl::StatusOr<Eigen::VectorXd> NullVector(const Eigen::MatrixXd& a, const char* what) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeFullV);
  const Eigen::VectorXd& s = svd.singularValues();
  const int n = static_cast<int>(s.size());
  if (n < a.cols() || s(n - 2) <= kRankTolerance * s(0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "degenerate configuration: the ", what,
        " system is rank-deficient (the points do not determine the pose; spread them over "
        "the image and do not put them on one line)"));
  }
  return Eigen::VectorXd(svd.matrixV().col(a.cols() - 1));
}

// Linear start for points on one plane. `plane_from_world` maps the normalised world points
// onto z = 0 of a plane frame; there each bearing b satisfies b x (H (qx, qy, 1)) = 0 with
// H = [r1 r2 t] of cam_from_plane (a homography on bearings, so valid beyond 90 degrees).
absl::StatusOr<Eigen::Isometry3d> PlanarStart(const std::vector<Eigen::Vector3d>& points,
                                              const std::vector<Eigen::Vector3d>& bearings) {
  const int n = static_cast<int>(points.size());
  Eigen::MatrixXd a(3 * n, 9);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d q(points[i].x(), points[i].y(), 1.0);
    const Eigen::Matrix3d s = Skew(bearings[i]);
    // (b x H q)_r = sum_c s(r, c) (H q)_c = sum_c sum_k s(r, c) H(c, k) q_k.
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 3; ++k) a(3 * i + r, 3 * c + k) = s(r, c) * q(k);
  }
  auto h = NullVector(a, "planar");
  if (!h.ok()) return h.status();
  Eigen::Matrix3d hm;
  hm << (*h)(0), (*h)(1), (*h)(2), (*h)(3), (*h)(4), (*h)(5), (*h)(6), (*h)(7), (*h)(8);
  double lambda = 2.0 / (hm.col(0).norm() + hm.col(1).norm());
  // The sign that puts the points along their bearings rather than opposite.
  double agreement = 0.0;
  for (int i = 0; i < n; ++i) agreement += bearings[i].dot(hm * Eigen::Vector3d(points[i].x(), points[i].y(), 1.0));
  if (agreement < 0.0) lambda = -lambda;
  Eigen::Matrix3d r;
  r.col(0) = lambda * hm.col(0);
  r.col(1) = lambda * hm.col(1);
  r.col(2) = r.col(0).cross(r.col(1));
  Eigen::Isometry3d cam_from_plane = Eigen::Isometry3d::Identity();
  cam_from_plane.linear() = NearestRotation(r);
  cam_from_plane.translation() = lambda * hm.col(2);
  return cam_from_plane;
}

// Linear start for points in general position: b x (P (X, 1)) = 0 with P = [R | t].
absl::StatusOr<Eigen::Isometry3d> GeneralStart(const std::vector<Eigen::Vector3d>& points,
                                               const std::vector<Eigen::Vector3d>& bearings) {
  const int n = static_cast<int>(points.size());
  Eigen::MatrixXd a(3 * n, 12);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector4d x = points[i].homogeneous();
    const Eigen::Matrix3d s = Skew(bearings[i]);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 4; ++k) a(3 * i + r, 4 * c + k) = s(r, c) * x(k);
  }
  auto p = NullVector(a, "linear");
  if (!p.ok()) return p.status();
  Matrix3x4 pm;
  for (int c = 0; c < 3; ++c)
    for (int k = 0; k < 4; ++k) pm(c, k) = (*p)(4 * c + k);
  // P and -P fit alike; only one has a rotation (positive determinant) on the left.
  if (pm.leftCols<3>().determinant() < 0.0) pm = -pm;
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(pm.leftCols<3>());
  const double lambda = 3.0 / svd.singularValues().sum();
  Eigen::Isometry3d cam_from_world = Eigen::Isometry3d::Identity();
  cam_from_world.linear() = NearestRotation(pm.leftCols<3>());
  cam_from_world.translation() = lambda * pm.col(3);
  return cam_from_world;
}

// Levenberg-Marquardt on cam_from_world, perturbed on the left by a rotation vector and a
// translation; `residuals(pose, &r)` returns false where the pose cannot be evaluated (a
// point leaves the model's field of view), which counts as a failed step. Central
// differences: 12 evaluations of a few thousand points per iteration cost nothing here, and
// they keep the residuals model-agnostic.
template <typename Residuals>
Eigen::Isometry3d Refine(const Eigen::Isometry3d& start, double translation_scale, Residuals residuals) {
  auto perturbed = [](const Eigen::Isometry3d& pose, const Eigen::Matrix<double, 6, 1>& delta) {
    Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
    const double angle = delta.head<3>().norm();
    if (angle > 0.0) step.linear() = Eigen::AngleAxisd(angle, delta.head<3>() / angle).toRotationMatrix();
    step.translation() = delta.tail<3>();
    return step * pose;
  };
  Eigen::Isometry3d pose = start;
  Eigen::VectorXd r;
  if (!residuals(pose, &r)) return pose;
  double cost = r.squaredNorm();
  double damping = -1.0;
  Eigen::VectorXd r_plus, r_minus;
  for (int iteration = 0; iteration < 100 && cost > 0.0; ++iteration) {
    Eigen::MatrixXd jacobian(r.size(), 6);
    bool ok = true;
    for (int k = 0; k < 6 && ok; ++k) {
      const double h = k < 3 ? 1e-6 : 1e-6 * translation_scale;
      Eigen::Matrix<double, 6, 1> delta = Eigen::Matrix<double, 6, 1>::Zero();
      delta(k) = h;
      ok = residuals(perturbed(pose, delta), &r_plus) && residuals(perturbed(pose, -delta), &r_minus);
      if (ok) jacobian.col(k) = (r_plus - r_minus) / (2.0 * h);
    }
    if (!ok) break;
    const Eigen::Matrix<double, 6, 6> jtj = jacobian.transpose() * jacobian;
    const Eigen::Matrix<double, 6, 1> jtr = jacobian.transpose() * r;
    if (damping < 0.0) damping = 1e-6 * jtj.diagonal().maxCoeff();
    bool improved = false;
    for (int attempt = 0; attempt < 20 && !improved; ++attempt) {
      Eigen::Matrix<double, 6, 6> a = jtj;
      a.diagonal() += damping * jtj.diagonal().cwiseMax(1e-12);
      const Eigen::Matrix<double, 6, 1> delta = a.ldlt().solve(-jtr);
      const Eigen::Isometry3d candidate = perturbed(pose, delta);
      Eigen::VectorXd rc;
      if (residuals(candidate, &rc) && rc.squaredNorm() < cost) {
        const double previous = cost;
        pose = candidate;
        r = rc;
        cost = rc.squaredNorm();
        damping = std::max(damping / 10.0, 1e-15);
        improved = true;
        if (previous - cost <= 1e-14 * previous) return pose;
      } else {
        damping *= 10.0;
      }
    }
    if (!improved) break;
  }
  return pose;
}

}  // namespace

absl::StatusOr<CameraPoseResult> SolveCameraPose(const CameraModel& model,
                                                 const std::vector<Eigen::Vector3d>& world,
                                                 const std::vector<Eigen::Vector2d>& pixels) {
  if (world.size() != pixels.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(world.size(), " world points but ", pixels.size(), " pixels"));
  }
  const int n = static_cast<int>(world.size());
  if (n < 4) {
    return absl::InvalidArgumentError(
        absl::StrCat("a camera pose needs at least 4 point pairs, got ", n));
  }
  std::vector<Eigen::Vector3d> bearings(n);
  for (int i = 0; i < n; ++i) {
    if (!world[i].allFinite() || !pixels[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("pair ", i + 1, " is not finite"));
    }
    if (!model.InImage(pixels[i])) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "pair %d: pixel (%g, %g) is outside the %dx%d image", i + 1, pixels[i].x(),
          pixels[i].y(), model.width(), model.height()));
    }
    bearings[i] = model.CamFromImg(pixels[i]).normalized();
  }

  // The given pixels are in the image, so their rays are what the camera sees, even where a
  // model's field of view is set narrower (derived from an image circle the sensor crops, or
  // chosen to leave out a lens rim): widen it to cover every pixel's ray for the solve and the
  // report. A point whose reprojection then falls outside is a real outlier.
  double widest = 0.0;
  for (const Eigen::Vector3d& b : bearings) widest = std::max(widest, std::atan2(b.head<2>().norm(), b.z()));
  const CameraModel imaging = model.Visit([&](const auto& m) {
    auto wider = m;
    if constexpr (requires { wider.max_incidence_rad; }) {
      wider.max_incidence_rad = std::min(M_PI, std::max(wider.max_incidence_rad, widest + 2.0 * M_PI / 180.0));
    }
    return CameraModel(wider);
  });

  // Centre and scale the world points (mean distance sqrt(3)), so that the linear systems are
  // balanced whatever the unit or the origin; their principal axes tell line, plane or volume.
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& x : world) centroid += x;
  centroid /= n;
  Eigen::MatrixXd centred(n, 3);
  double mean_distance = 0.0;
  for (int i = 0; i < n; ++i) {
    centred.row(i) = (world[i] - centroid).transpose();
    mean_distance += (world[i] - centroid).norm();
  }
  mean_distance /= n;
  if (!(mean_distance > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "degenerate configuration: the ", n, " world points all lie at one place"));
  }
  const double scale = mean_distance / std::sqrt(3.0);
  Eigen::JacobiSVD<Eigen::MatrixXd> spread(centred, Eigen::ComputeThinV);
  const Eigen::Vector3d sv = spread.singularValues();
  if (sv(1) <= 1e-6 * sv(0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "degenerate configuration: the ", n,
        " world points lie on one line (a camera can turn about it unseen)"));
  }
  Eigen::Matrix3d axes = spread.matrixV();  // columns: principal axes, normal last
  if (axes.determinant() < 0.0) axes.col(2) = -axes.col(2);
  const bool planar = sv(2) < kPlanarRatio * sv(0);
  if (!planar && n < 6) {
    return absl::InvalidArgumentError(absl::StrCat(
        "points off one plane need at least 6 pairs for the linear start, got ", n));
  }

  // normalised = axes^T (world - centroid) / scale for the planar start (z ~ 0 there), or
  // (world - centroid) / scale for the general one.
  std::vector<Eigen::Vector3d> normalised(n);
  const Eigen::Matrix3d frame = planar ? axes : Eigen::Matrix3d::Identity();
  for (int i = 0; i < n; ++i) normalised[i] = frame.transpose() * (world[i] - centroid) / scale;
  auto start = planar ? PlanarStart(normalised, bearings) : GeneralStart(normalised, bearings);
  if (!start.ok()) return start.status();
  // Back to world units: p_cam = R frame^T (X - c) + scale t.
  Eigen::Isometry3d cam_from_world = Eigen::Isometry3d::Identity();
  cam_from_world.linear() = start->linear() * frame.transpose();
  cam_from_world.translation() = scale * start->translation() - cam_from_world.linear() * centroid;

  // 1. Chordal distance between bearing and direction to the point: defined everywhere on the
  //    sphere (unlike a pixel, which a point outside the field of view does not have), and zero
  //    only where they agree, so the start may be rough.
  cam_from_world = Refine(cam_from_world, scale, [&](const Eigen::Isometry3d& pose, Eigen::VectorXd* r) {
    r->resize(3 * n);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = pose * world[i];
      const double norm = p.norm();
      if (!(norm > 0.0)) return false;
      r->segment<3>(3 * i) = p / norm - bearings[i];
    }
    return true;
  });
  // 2. Reprojection error in pixels, which is what the clicks' noise is measured in (angles
  //    would weight the fisheye's rim, where a pixel spans a smaller angle, too little).
  auto pixel_residuals = [&](const Eigen::Isometry3d& pose, Eigen::VectorXd* r) {
    r->resize(2 * n);
    for (int i = 0; i < n; ++i) {
      Eigen::Vector2d projected;
      if (!imaging.ImgFromCam(pose * world[i], &projected)) return false;
      r->segment<2>(2 * i) = projected - pixels[i];
    }
    return true;
  };
  cam_from_world = Refine(cam_from_world, scale, pixel_residuals);

  CameraPoseResult result;
  result.world_from_cam = cam_from_world.inverse();
  result.points = n;
  result.residuals_px.resize(n);
  double sum_px = 0.0, sum_deg = 0.0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p = cam_from_world * world[i];
    Eigen::Vector2d projected;
    const double px = imaging.ImgFromCam(p, &projected) ? (projected - pixels[i]).norm()
                                                      : std::numeric_limits<double>::infinity();
    // atan2 rather than acos: acos loses half the digits near zero, where good fits are.
    const Eigen::Vector3d d = p.normalized();
    const double deg = std::atan2(d.cross(bearings[i]).norm(), d.dot(bearings[i])) * 180.0 / M_PI;
    result.residuals_px[i] = px;
    sum_px += px * px;
    sum_deg += deg * deg;
    result.max_px = std::max(result.max_px, px);
    result.max_deg = std::max(result.max_deg, deg);
  }
  result.rms_px = std::sqrt(sum_px / n);
  result.rms_deg = std::sqrt(sum_deg / n);
  return result;
}

}  // namespace excaview::calib
