#include "calib/dlt.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <string>
#include <system_error>
#include <utility>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>
#include <Eigen/SVD>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"
#include "calib/csv_rows.h"

namespace excaview::calib {
namespace {

constexpr int kMinPairs = 6;

// Spread of the normalised world points along their weakest axis relative to their strongest,
// at or below which they count as collinear or coplanar. Coordinates written with six
// significant digits cannot describe a thinner shape, so below this the depth is rounding.
// Thicker but still thin point sets are left to the ambiguity test, which weighs the depth
// against the pixel noise.
constexpr double kMinRelativeSpread = 1e-6;

// The normalised DLT system has 11 degrees of freedom; if its second-smallest singular value
// is this small relative to the largest, the system is numerically rank-deficient and the
// eigenvector picked would be arbitrary.
constexpr double kRankTolerance = 1e-8;

// With noisy pixels the smallest singular value is the residual of the best P and the
// second-smallest that of the best P orthogonal to it. When they approach each other, the
// data cannot tell the two apart: nearly coplanar points with 0.5 px noise give a ratio above
// 0.9 and a P that is wrong by thousands of pixels off the plane, while well-spread points give
// ratios below 0.2 even with 6 pairs. The error in P's direction grows like
// ratio / (1 - ratio), so at 0.5 P is no longer determined.
constexpr double kMaxAmbiguity = 0.5;

absl::Status Invalid(absl::string_view message) { return absl::InvalidArgumentError(message); }

// Hartley's normalisation: the centroid moves to the origin and the mean distance from it
// becomes sqrt(Dim), so that every entry of the DLT system is of order one whatever the units
// and offsets of the input; without it, world coordinates like UTM eastings (1e5 - 1e6 m) make
// B^T B hopelessly ill-conditioned.
template <int Dim>
struct Normalisation {
  using Point = Eigen::Matrix<double, Dim, 1>;
  Eigen::Matrix<double, Dim + 1, Dim + 1> transform;  // normalised = transform * (p, 1)
  std::vector<Point> points;                          // the normalised points
};

template <int Dim>
absl::StatusOr<Normalisation<Dim>> Normalise(
    const std::vector<Eigen::Matrix<double, Dim, 1>>& points, absl::string_view what) {
  using Point = Eigen::Matrix<double, Dim, 1>;
  Point centroid = Point::Zero();
  for (const Point& p : points) centroid += p;
  centroid /= static_cast<double>(points.size());
  double mean_distance = 0.0;
  for (const Point& p : points) mean_distance += (p - centroid).norm();
  mean_distance /= static_cast<double>(points.size());
  // Relative to the coordinates' size, so that distinct points far from the origin still count.
  const double resolution = 1e-12 * std::max(1.0, centroid.cwiseAbs().maxCoeff());
  if (!(mean_distance > resolution)) {
    return Invalid(absl::StrCat("degenerate configuration: all ", points.size(), " ", what,
                                " are at the same place"));
  }
  Normalisation<Dim> result;
  const double scale = std::sqrt(static_cast<double>(Dim)) / mean_distance;
  result.transform.setIdentity();
  result.transform.template topLeftCorner<Dim, Dim>() *= scale;
  result.transform.template topRightCorner<Dim, 1>() = -scale * centroid;
  result.points.reserve(points.size());
  for (const Point& p : points) result.points.push_back(scale * (p - centroid));
  return result;
}

// A camera can be fitted to any 3D points that span space; points on one plane or one line
// leave columns of P undetermined. Named separately from the general rank test because it is
// by far the most common cause (targets on the ground, points along a wall). Returns the
// thickness: the spread along the weakest axis over that along the strongest.
absl::StatusOr<double> WorldThickness(const std::vector<Eigen::Vector3d>& centred) {
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& p : centred) scatter += p * p.transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter, Eigen::EigenvaluesOnly);
  // Ascending eigenvalues of the scatter are the squared spreads along the principal axes.
  const Eigen::Vector3d spread = eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  if (spread(1) <= kMinRelativeSpread * spread(2)) {
    return Invalid(absl::StrFormat(
        "degenerate configuration: the %d world points are collinear (spread across the line "
        "%.3g of the spread along it); DLT needs points that span all three dimensions",
        centred.size(), spread(1) / spread(2)));
  }
  if (spread(0) <= kMinRelativeSpread * spread(2)) {
    return Invalid(absl::StrFormat(
        "degenerate configuration: the %d world points are coplanar (thickness %.3g of their "
        "extent); DLT needs points off the plane as well, e.g. on a pole or a second wall",
        centred.size(), spread(0) / spread(2)));
  }
  return spread(0) / spread(2);
}

}  // namespace

double ReprojectionErrorPx(const ProjectionMatrix& P, const Eigen::Vector3d& world,
                           const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d projected = P * world.homogeneous();
  if (projected.z() == 0.0) return std::numeric_limits<double>::infinity();
  return (projected.hnormalized() - pixel).norm();
}

absl::StatusOr<DltResult> SolveDlt(const std::vector<Eigen::Vector3d>& world,
                                   const std::vector<Eigen::Vector2d>& pixels) {
  if (world.size() != pixels.size()) {
    return Invalid(absl::StrCat("DLT needs as many pixels as world points, got ", world.size(),
                                " world points and ", pixels.size(), " pixels"));
  }
  const int n = static_cast<int>(world.size());
  if (n < kMinPairs) {
    return Invalid(absl::StrCat("DLT needs at least ", kMinPairs, " point pairs, got ", n));
  }
  for (int i = 0; i < n; ++i) {
    if (!world[i].allFinite() || !pixels[i].allFinite()) {
      return Invalid(absl::StrCat("point pair ", i + 1, " holds a non-finite number"));
    }
  }

  absl::StatusOr<Normalisation<3>> world_n = Normalise<3>(world, "world points");
  if (!world_n.ok()) return world_n.status();
  const absl::StatusOr<double> thickness = WorldThickness(world_n->points);
  if (!thickness.ok()) return thickness.status();
  absl::StatusOr<Normalisation<2>> pixels_n = Normalise<2>(pixels, "pixels");
  if (!pixels_n.ok()) return pixels_n.status();

  // Each pair gives two rows of B p = 0 for p = P's rows stacked, from u = P0.X / P2.X and
  // v = P1.X / P2.X multiplied out.
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(2 * n, 12);
  for (int i = 0; i < n; ++i) {
    const Eigen::RowVector4d x = world_n->points[i].homogeneous().transpose();
    const Eigen::Vector2d& uv = pixels_n->points[i];
    b.block<1, 4>(2 * i, 0) = x;
    b.block<1, 4>(2 * i, 8) = -uv.x() * x;
    b.block<1, 4>(2 * i + 1, 4) = x;
    b.block<1, 4>(2 * i + 1, 8) = -uv.y() * x;
  }
  // The right singular vector of B with the smallest singular value is the eigenvector of
  // B^T B with the smallest eigenvalue; taking it from B directly avoids squaring B's
  // condition number.
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(b, Eigen::ComputeFullV);
  const Eigen::VectorXd& sigma = svd.singularValues();  // descending
  if (!(sigma(10) > kRankTolerance * sigma(0))) {
    return Invalid(absl::StrFormat(
        "degenerate configuration: the %d pairs do not determine P (the DLT system is "
        "rank-deficient, second-smallest singular value %.3g of the largest)",
        n, sigma(10) / sigma(0)));
  }
  if (!(sigma(11) < kMaxAmbiguity * sigma(10))) {
    return Invalid(absl::StrFormat(
        "degenerate configuration: the %d pairs do not determine P, a second, different P fits "
        "them almost as well (smallest singular values of the normalised DLT system %.3g and "
        "%.3g). Either the world points are nearly coplanar or collinear for the pixel noise "
        "(their thickness is %.3g of their extent) or some pairs are far off",
        n, sigma(11), sigma(10), *thickness));
  }
  const Eigen::VectorXd p = svd.matrixV().col(11);
  ProjectionMatrix normalised_p;
  normalised_p << p.segment<4>(0).transpose(), p.segment<4>(4).transpose(),
      p.segment<4>(8).transpose();

  ProjectionMatrix projection = pixels_n->transform.inverse() * normalised_p * world_n->transform;
  // An affine camera (last row (0, 0, 0, c)) fits pixels of an orthographic projection exactly;
  // it has no optical axis to scale by and no finite centre, so it is not a pinhole.
  const double axis_norm = projection.row(2).head<3>().norm();
  if (!(axis_norm > 1e-12 * projection.norm())) {
    return Invalid(
        absl::StrCat("the ", n,
                     " pairs fit a camera at infinity (an affine, orthographic projection), not a "
                     "perspective one"));
  }
  projection /= axis_norm;

  // The eigenvector's sign is arbitrary; the camera's is not: points are in front of it.
  int in_front = 0;
  for (const Eigen::Vector3d& x : world) in_front += projection.row(2).dot(x.homogeneous()) > 0.0;
  if (in_front < n - in_front) {
    projection = -projection;
    in_front = n - in_front;
  }
  if (in_front < n) {
    int first_behind = 0;
    while (projection.row(2).dot(world[first_behind].homogeneous()) > 0.0) ++first_behind;
    return Invalid(
        absl::StrCat(n - in_front, " of the ", n,
                     " points lie behind the fitted camera (the first is pair ", first_behind + 1,
                     "): the pairs are not the views of one perspective camera; look for a "
                     "wrong pair or swapped columns"));
  }

  DltResult result;
  result.P = projection;
  result.points = n;
  double sum_squared = 0.0;
  for (int i = 0; i < n; ++i) {
    const double error = ReprojectionErrorPx(projection, world[i], pixels[i]);
    sum_squared += error * error;
    result.max_px = std::max(result.max_px, error);
  }
  result.rms_px = std::sqrt(sum_squared / n);
  return result;
}

absl::StatusOr<PinholeDecomposition> DecomposeProjection(const ProjectionMatrix& P) {
  if (!P.allFinite()) return Invalid("the projection matrix holds a non-finite number");
  const Eigen::Matrix3d m = P.leftCols<3>();
  const double det = m.determinant();
  const double norm = m.norm();
  if (!(std::abs(det) > 1e-12 * norm * norm * norm)) {
    return Invalid(
        "the projection matrix's left 3x3 block is singular: a camera at infinity "
        "(affine) or not a camera; it has no pinhole decomposition");
  }
  if (det < 0.0) {
    return Invalid(
        "the projection matrix maps a mirrored world (its left 3x3 block has a "
        "negative determinant): is the world frame left-handed, or are u and v "
        "swapped?");
  }
  // RQ from QR: with J the row-reversing permutation, (J M)^T = Q U gives
  // M = (J U^T J) (J Q^T), upper triangular times orthogonal.
  const Eigen::Matrix3d j = Eigen::Matrix3d::Identity().rowwise().reverse();
  const Eigen::HouseholderQR<Eigen::Matrix3d> qr((j * m).transpose());
  const Eigen::Matrix3d q = qr.householderQ();
  const Eigen::Matrix3d u = qr.matrixQR().triangularView<Eigen::Upper>();
  Eigen::Matrix3d k = j * u.transpose() * j;
  Eigen::Matrix3d r = j * q.transpose();
  // K D D R with D = diag(+-1) makes K's diagonal positive; then det R = det M / det K > 0.
  const Eigen::Vector3d signs =
      k.diagonal().unaryExpr([](double d) { return d < 0.0 ? -1.0 : 1.0; });
  k = k * signs.asDiagonal();
  r = signs.asDiagonal() * r;

  PinholeDecomposition result;
  result.cam_from_world = Eigen::Isometry3d::Identity();
  result.cam_from_world.linear() = r;
  result.cam_from_world.translation() = k.triangularView<Eigen::Upper>().solve(P.col(3));
  result.K = k / k(2, 2);
  return result;
}

absl::StatusOr<std::vector<PointPair>> ReadPointPairsCsv(const std::filesystem::path& path) {
  std::error_code error;
  if (std::filesystem::is_directory(path, error)) {
    return absl::NotFoundError(absl::StrCat("'", path.string(), "' is a directory, not a file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
  const auto at = [&path](int line, absl::string_view message) {
    return Invalid(absl::StrCat(path.string(), ":", line, ": ", message));
  };

  constexpr std::array<absl::string_view, 5> kColumns = {"X", "Y", "Z", "u", "v"};
  std::vector<PointPair> pairs;
  bool have_header = false;
  for (CsvRows rows(in); rows.Next();) {
    const int number = rows.number();
    const absl::string_view line = rows.line();
    const std::vector<absl::string_view>& fields = rows.fields();
    if (!have_header) {
      if (!std::equal(fields.begin(), fields.end(), kColumns.begin(), kColumns.end())) {
        return at(number, absl::StrCat("expected the header 'X,Y,Z,u,v', found '", line, "'"));
      }
      have_header = true;
      continue;
    }
    if (fields.size() != kColumns.size()) {
      return at(number, absl::StrCat("expected 5 comma-separated numbers (X,Y,Z,u,v), found ",
                                     fields.size(), " fields"));
    }
    std::array<double, 5> values{};
    for (size_t i = 0; i < fields.size(); ++i) {
      if (fields[i].empty()) return at(number, absl::StrCat("column ", kColumns[i], " is empty"));
      if (!absl::SimpleAtod(fields[i], &values[i])) {
        return at(number,
                  absl::StrCat("column ", kColumns[i], ": '", fields[i], "' is not a number"));
      }
      if (!std::isfinite(values[i])) {
        return at(number, absl::StrCat("column ", kColumns[i], ": '", fields[i],
                                       "' is not a finite number"));
      }
    }
    pairs.push_back({Eigen::Vector3d(values[0], values[1], values[2]),
                     Eigen::Vector2d(values[3], values[4]), number});
  }
  if (in.bad()) return absl::DataLossError(absl::StrCat("error reading '", path.string(), "'"));
  if (!have_header) {
    return Invalid(absl::StrCat(path.string(), ": no header 'X,Y,Z,u,v' (the file has no data)"));
  }
  return pairs;
}

}  // namespace excaview::calib
