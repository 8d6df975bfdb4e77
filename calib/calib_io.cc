#include "calib/calib_io.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <Eigen/QR>
#include <opencv2/core.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"

namespace excaview::calib {
namespace {

// ---------------------------------------------------------------------------------------------
// OCamCalib text files

absl::StatusOr<std::string> ReadWholeFile(const std::filesystem::path& path) {
  std::error_code error;
  if (std::filesystem::is_directory(path, error)) {
    return absl::NotFoundError(absl::StrCat("'", path.string(), "' is a directory, not a file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) return absl::DataLossError(absl::StrCat("error reading '", path.string(), "'"));
  return std::move(text).str();
}

// The data lines of a toolbox file (no comments, no blank lines), handed out in order, with
// errors that point at "path:line:".
class OCamTextParser {
 public:
  struct Line {
    int number = 0;  // 1-based
    std::vector<absl::string_view> tokens;
  };

  OCamTextParser(const std::filesystem::path& path, absl::string_view text) : path_(path) {
    int number = 0;
    for (absl::string_view raw : absl::StrSplit(text, '\n')) {
      ++number;
      const absl::string_view line = absl::StripAsciiWhitespace(raw);  // also drops '\r'
      if (line.empty() || line.front() == '#') continue;
      lines_.push_back({number, absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty())});
    }
    // A final '\n' ends the last line rather than starting an empty one.
    last_line_ = std::max(1, absl::EndsWith(text, "\n") ? number - 1 : number);
  }

  absl::Status Error(int line, absl::string_view message) const {
    return absl::InvalidArgumentError(absl::StrCat(path_.string(), ":", line, ": ", message));
  }

  absl::StatusOr<Line> Next(absl::string_view what) {
    if (next_ == lines_.size()) {
      return Error(last_line_, absl::StrCat("file ends before the ", what));
    }
    return lines_[next_++];
  }

  absl::Status ExpectEnd() const {
    if (next_ == lines_.size()) return absl::OkStatus();
    return Error(lines_[next_].number, "unexpected data after the image size");
  }

  absl::StatusOr<double> Number(const Line& line, absl::string_view token) const {
    double value = 0.0;
    if (!absl::SimpleAtod(token, &value)) {
      return Error(line.number, absl::StrCat("'", token, "' is not a number"));
    }
    if (!std::isfinite(value)) {
      return Error(line.number, absl::StrCat("'", token, "' is not a finite number"));
    }
    return value;
  }

  // "<count> c0 c1 ...": a polynomial, lowest order first; returns its line number.
  absl::StatusOr<int> Polynomial(absl::string_view name, std::vector<double>* coefficients) {
    absl::StatusOr<Line> line = Next(absl::StrCat(name, " polynomial"));
    if (!line.ok()) return line.status();
    int count = 0;
    if (!absl::SimpleAtoi(line->tokens[0], &count) || count < 1) {
      return Error(line->number, absl::StrCat("expected the ", name,
                                              "-polynomial coefficient count, found '",
                                              line->tokens[0], "'"));
    }
    const size_t found = line->tokens.size() - 1;
    if (found != static_cast<size_t>(count)) {
      return Error(line->number, absl::StrCat("expected ", count, " ", name,
                                              "-polynomial coefficients, found ", found));
    }
    coefficients->clear();
    coefficients->reserve(found);
    for (size_t i = 1; i < line->tokens.size(); ++i) {
      absl::StatusOr<double> value = Number(*line, line->tokens[i]);
      if (!value.ok()) return value.status();
      coefficients->push_back(*value);
    }
    return line->number;
  }

  // A line of exactly N numbers; returns its line number.
  template <size_t N>
  absl::StatusOr<int> Numbers(absl::string_view what, std::array<double, N>* values) {
    absl::StatusOr<Line> line = Next(what);
    if (!line.ok()) return line.status();
    if (line->tokens.size() != N) {
      return Error(line->number, absl::StrCat("expected ", N, " numbers for the ", what,
                                              ", found ", line->tokens.size()));
    }
    for (size_t i = 0; i < N; ++i) {
      absl::StatusOr<double> value = Number(*line, line->tokens[i]);
      if (!value.ok()) return value.status();
      (*values)[i] = *value;
    }
    return line->number;
  }

 private:
  const std::filesystem::path& path_;
  std::vector<Line> lines_;
  size_t next_ = 0;
  int last_line_ = 1;
};

// The toolbox's comment headers, so that its own tools and readers recognise the file.
constexpr absl::string_view kDirectHeader =
    "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These "
    "are used by cam2world";
constexpr absl::string_view kInverseHeader =
    "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). "
    "These are used by world2cam";
constexpr absl::string_view kCentreHeader =
    "#center: \"row\" and \"column\", starting from 0 (C convention)";
constexpr absl::string_view kAffineHeader = "#affine parameters \"c\", \"d\", \"e\"";
constexpr absl::string_view kSizeHeader = "#image size: \"height\" and \"width\"";

// %.17g reads back to the same double.
void AppendNumbers(std::string* out, const std::vector<double>& values) {
  *out += absl::StrJoin(values, " ", [](std::string* s, double v) {
    absl::StrAppendFormat(s, "%.17g", v);
  });
  *out += "\n\n";
}

// ---------------------------------------------------------------------------------------------
// OpenCV FileStorage

// The numbers of an `!!opencv-matrix` node or of a plain sequence, row-major.
absl::StatusOr<std::vector<double>> ReadYamlNumbers(const cv::FileStorage& storage,
                                                    const std::filesystem::path& path,
                                                    const char* name, size_t expected_count) {
  const cv::FileNode node = storage[name];
  if (node.empty() || node.isNone()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path.string(), ": missing node '", name, "'"));
  }
  std::vector<double> values;
  try {
    if (node.isSeq()) {
      for (const cv::FileNode& item : node) {
        if (!item.isReal() && !item.isInt()) {
          return absl::InvalidArgumentError(
              absl::StrCat(path.string(), ": '", name, "' holds a value that is not a number"));
        }
        values.push_back(static_cast<double>(item));
      }
    } else {
      cv::Mat matrix;
      node >> matrix;
      if (matrix.empty()) {
        return absl::InvalidArgumentError(
            absl::StrCat(path.string(), ": '", name, "' is not a matrix or a list of numbers"));
      }
      cv::Mat as_double;
      matrix.reshape(1, 1).convertTo(as_double, CV_64F);
      values.assign(as_double.begin<double>(), as_double.end<double>());
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(path.string(), ": cannot read '", name, "': ", e.what()));
  }
  if (values.size() != expected_count) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": '", name, "' must have ",
                                                   expected_count, " values, found ",
                                                   values.size()));
  }
  for (double v : values) {
    if (!std::isfinite(v)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path.string(), ": '", name, "' holds a non-finite value"));
    }
  }
  return values;
}

// ---------------------------------------------------------------------------------------------
// Polynomial fits for MakeEquidistantOCam

// Least squares for coefficients of the given powers of x, with each column scaled to unit norm
// first, which keeps the Vandermonde-like system well conditioned enough for degree ~20 on
// |x| <= pi / 2.
std::vector<double> FitPowers(const std::vector<double>& x, const std::vector<double>& y,
                              const std::vector<double>& weight, const std::vector<int>& powers) {
  const Eigen::Index rows = static_cast<Eigen::Index>(x.size());
  const Eigen::Index cols = static_cast<Eigen::Index>(powers.size());
  Eigen::MatrixXd a(rows, cols);
  Eigen::VectorXd b(rows);
  for (Eigen::Index i = 0; i < rows; ++i) {
    for (Eigen::Index j = 0; j < cols; ++j) a(i, j) = weight[i] * std::pow(x[i], powers[j]);
    b(i) = weight[i] * y[i];
  }
  const Eigen::VectorXd column_norm = a.colwise().norm().transpose();
  for (Eigen::Index j = 0; j < cols; ++j) a.col(j) /= column_norm(j);
  const Eigen::VectorXd scaled = a.colPivHouseholderQr().solve(b);
  std::vector<double> coefficients(static_cast<size_t>(powers.back()) + 1, 0.0);
  for (Eigen::Index j = 0; j < cols; ++j) coefficients[powers[j]] = scaled(j) / column_norm(j);
  return coefficients;
}

// x / tan(x), the ideal equidistant lens's -z / k at incidence x.
double XCotX(double x) { return std::abs(x) < 1e-8 ? 1.0 : x * std::cos(x) / std::sin(x); }

}  // namespace

absl::StatusOr<OCamModel> ReadOCamCalib(const std::filesystem::path& path) {
  absl::StatusOr<std::string> text = ReadWholeFile(path);
  if (!text.ok()) return text.status();
  OCamTextParser parser(path, *text);
  OCamModel model;

  const absl::StatusOr<int> pol_line = parser.Polynomial("direct", &model.pol);
  if (!pol_line.ok()) return pol_line.status();
  if (!(model.pol[0] < 0.0)) {
    // The toolbox's camera looks along -z, so the central ray needs z(0) < 0.
    return parser.Error(*pol_line, absl::StrCat("the direct polynomial's constant term must be "
                                                "negative, found ",
                                                model.pol[0]));
  }
  const absl::StatusOr<int> invpol_line = parser.Polynomial("inverse", &model.invpol);
  if (!invpol_line.ok()) return invpol_line.status();

  std::array<double, 2> centre{};
  const absl::StatusOr<int> centre_line = parser.Numbers("centre (row, column)", &centre);
  if (!centre_line.ok()) return centre_line.status();
  model.xc = centre[0];
  model.yc = centre[1];

  std::array<double, 3> affine{};
  const absl::StatusOr<int> affine_line = parser.Numbers("affine parameters c, d, e", &affine);
  if (!affine_line.ok()) return affine_line.status();
  model.c = affine[0];
  model.d = affine[1];
  model.e = affine[2];
  if (std::abs(model.c - model.d * model.e) < 1e-12) {
    return parser.Error(*affine_line, "the affine map [c d; e 1] is singular (c - d*e = 0)");
  }

  std::array<double, 2> size{};
  const absl::StatusOr<int> size_line = parser.Numbers("image size (height, width)", &size);
  if (!size_line.ok()) return size_line.status();
  for (double s : size) {
    if (!(s >= 1.0 && s <= 1e6 && s == std::floor(s))) {
      return parser.Error(*size_line, absl::StrCat("image height and width must be positive "
                                                   "integers, found ",
                                                   size[0], " ", size[1]));
    }
  }
  model.height = static_cast<int>(size[0]);
  model.width = static_cast<int>(size[1]);
  if (absl::Status end = parser.ExpectEnd(); !end.ok()) return end;

  // Consistency that the toolbox guarantees; a file without it is not a calibration.
  if (!(model.xc + 0.5 > 0.0 && model.xc + 0.5 < model.height && model.yc + 0.5 > 0.0 &&
        model.yc + 0.5 < model.width)) {
    return parser.Error(*centre_line, absl::StrCat("centre (", model.xc, ", ", model.yc,
                                                   ") is outside the ", model.height, "x",
                                                   model.width, " image"));
  }
  model.DeriveMaxIncidence();
  return model;
}

absl::Status WriteOCamCalib(const OCamModel& model, const std::filesystem::path& path) {
  if (model.pol.empty() || model.invpol.empty() || model.width <= 0 || model.height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("refusing to write an incomplete OCam model to '", path.string(), "'"));
  }
  std::string text;
  const auto section = [&text](absl::string_view header) {
    absl::StrAppend(&text, header, "\n\n");
  };
  const auto polynomial = [&text](const std::vector<double>& coefficients) {
    absl::StrAppend(&text, coefficients.size(), " ");
    AppendNumbers(&text, coefficients);
  };
  section(kDirectHeader);
  polynomial(model.pol);
  section(kInverseHeader);
  polynomial(model.invpol);
  section(kCentreHeader);
  AppendNumbers(&text, {model.xc, model.yc});
  section(kAffineHeader);
  AppendNumbers(&text, {model.c, model.d, model.e});
  section(kSizeHeader);
  absl::StrAppend(&text, model.height, " ", model.width, "\n");

  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot open '", path.string(), "' for writing"));
  }
  out << text;
  out.close();
  if (!out) return absl::DataLossError(absl::StrCat("error writing '", path.string(), "'"));
  return absl::OkStatus();
}

absl::StatusOr<KannalaBrandtModel> ReadOpenCvFisheyeYaml(const std::filesystem::path& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
  }
  cv::FileStorage storage;
  try {
    if (!storage.open(path.string(), cv::FileStorage::READ)) {
      return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(path.string(), ": not an OpenCV FileStorage file: ", e.what()));
  }
  absl::StatusOr<std::vector<double>> camera = ReadYamlNumbers(storage, path, "camera_matrix", 9);
  if (!camera.ok()) return camera.status();
  absl::StatusOr<std::vector<double>> dist = ReadYamlNumbers(storage, path, "dist_coeffs", 4);
  if (!dist.ok()) return dist.status();
  absl::StatusOr<std::vector<double>> resolution =
      ReadYamlNumbers(storage, path, "resolution", 2);
  if (!resolution.ok()) return resolution.status();

  const std::vector<double>& m = *camera;
  if (!(m[0] > 0.0 && m[4] > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(path.string(), ": camera_matrix needs positive fx and fy"));
  }
  // The model has no skew; a matrix that is not [fx 0 cx; 0 fy cy; 0 0 1] is not this model.
  if (m[1] != 0.0 || m[3] != 0.0 || m[6] != 0.0 || m[7] != 0.0 || m[8] != 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        path.string(), ": camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1], found [",
        absl::StrJoin(m, " "), "]"));
  }
  const std::vector<double>& r = *resolution;
  for (double s : r) {
    if (!(s >= 1.0 && s <= 1e6 && s == std::floor(s))) {
      return absl::InvalidArgumentError(absl::StrCat(
          path.string(), ": resolution must be two positive integers (width, height), found ",
          r[0], " ", r[1]));
    }
  }

  KannalaBrandtModel model;
  model.fx = m[0];
  model.fy = m[4];
  // OpenCV puts the first pixel's centre at 0, the project at 0.5.
  model.cx = m[2] + 0.5;
  model.cy = m[5] + 0.5;
  std::copy(dist->begin(), dist->end(), model.k.begin());
  model.width = static_cast<int>(r[0]);
  model.height = static_cast<int>(r[1]);
  if (!(model.cx > 0.0 && model.cx < model.width && model.cy > 0.0 && model.cy < model.height)) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": principal point (", m[2],
                                                   ", ", m[5], ") is outside the ", model.width,
                                                   "x", model.height, " image"));
  }
  model.DeriveMaxIncidence();
  return model;
}

OCamModel MakeEquidistantOCam(int width, int height, double fov_deg, double circle_radius_px) {
  if (!(width > 0 && height > 0 && fov_deg > 0.0 && fov_deg < 360.0 && circle_radius_px > 0.0)) {
    // A programming error (the arguments are the simulator's constants), not a file's fault.
    std::fprintf(stderr, "MakeEquidistantOCam: invalid arguments %dx%d, fov %g, radius %g\n",
                 width, height, fov_deg, circle_radius_px);
    std::abort();
  }
  const double half_fov = 0.5 * fov_deg * std::numbers::pi / 180.0;
  const double radius = circle_radius_px;
  const double k = radius / half_fov;  // px per radian

  OCamModel model;
  model.width = width;
  model.height = height;
  model.xc = 0.5 * height - 0.5;
  model.yc = 0.5 * width - 0.5;
  model.c = 1.0;
  model.d = 0.0;
  model.e = 0.0;
  model.max_incidence_rad = half_fov;

  // Direct polynomial. In s = rho / radius and zeta = z / k the ideal lens is
  // zeta(s) = -XCotX(half_fov * s), independent of the pixel scale. Rows are weighted by how
  // much an error in zeta moves the ray's incidence, in pixels of the ideal lens
  // (k * d incidence = sin^2(x) / x * d zeta at x = half_fov * s), so the least squares
  // minimises the deviation from equidistance rather than from z. The toolbox's form: a1 = 0.
  constexpr int kSamples = 2001;
  std::vector<double> s(kSamples), zeta(kSamples), weight(kSamples);
  for (int i = 0; i < kSamples; ++i) {
    s[i] = static_cast<double>(i) / (kSamples - 1);
    const double x = half_fov * s[i];
    zeta[i] = -XCotX(x);
    weight[i] = x < 1e-8 ? x : std::sin(x) * std::sin(x) / x;
  }
  // The lowest degree (from the toolbox's usual 4) that is equidistant to 0.05 px.
  constexpr double kEquidistanceTolerancePx = 0.05;
  constexpr int kMaxDirectDegree = 8;
  std::vector<int> powers = {0, 2, 3, 4};
  double best_error = INFINITY;
  for (int degree = 4; degree <= kMaxDirectDegree; ++degree) {
    if (degree > 4) powers.push_back(degree);
    const std::vector<double> scaled = FitPowers(s, zeta, weight, powers);
    double max_error = 0.0;
    for (int i = 0; i < kSamples; ++i) {
      const double incidence = std::atan2(half_fov * s[i], -EvaluatePolynomial(scaled, s[i]));
      max_error = std::max(max_error, std::abs(k * incidence - radius * s[i]));
    }
    if (max_error < best_error) {
      best_error = max_error;
      // Back to pixels: z = k * zeta(rho / radius).
      model.pol.resize(scaled.size());
      for (size_t j = 0; j < scaled.size(); ++j) {
        model.pol[j] = k * scaled[j] / std::pow(radius, static_cast<double>(j));
      }
    }
    if (max_error < kEquidistanceTolerancePx) break;
  }

  // Inverse polynomial rho(theta), theta = atan(z / rho), fitted to the direct polynomial as the
  // toolbox's findinvpoly does: the lowest degree with a round-trip error under 0.01 px. The fit
  // reaches a bit beyond the circle, so rays at exactly the field-of-view edge round-trip, and at
  // least to the inscribed circle, where ReadOCamCalib's DeriveMaxIncidence puts the field of
  // view when the model comes back from a file without its max_incidence_rad.
  constexpr double kRoundTripTolerancePx = 0.01;
  constexpr int kMaxInverseDegree = 30;
  const double rho_end = std::max(1.02 * radius, 0.5 * std::min(width, height)) + 1.0;
  const int samples = static_cast<int>(std::ceil(rho_end / 0.25)) + 1;
  std::vector<double> rho, theta;
  rho.reserve(samples);
  theta.reserve(samples);
  for (int i = 0; i < samples; ++i) {
    const double r = rho_end * i / (samples - 1);
    const double z = EvaluatePolynomial(model.pol, r);
    // Past a turn of the direct polynomial rho(theta) is not a function; stop there.
    if (!theta.empty() && std::atan2(z, r) <= theta.back()) break;
    rho.push_back(r);
    theta.push_back(std::atan2(z, r));  // = atan(z / rho), -pi/2 at the centre
  }
  // Checked between the samples as well as at them.
  std::vector<double> check_rho, check_theta;
  for (size_t i = 0; i + 1 < rho.size(); ++i) {
    check_rho.push_back(0.5 * (rho[i] + rho[i + 1]));
    check_theta.push_back(std::atan2(EvaluatePolynomial(model.pol, check_rho.back()),
                                     check_rho.back()));
  }
  const std::vector<double> unit_weight(rho.size(), 1.0);
  std::vector<int> inverse_powers = {0};
  best_error = INFINITY;
  for (int degree = 1; degree <= kMaxInverseDegree; ++degree) {
    inverse_powers.push_back(degree);
    const std::vector<double> invpol = FitPowers(theta, rho, unit_weight, inverse_powers);
    double max_error = 0.0;
    for (size_t i = 0; i < rho.size(); ++i) {
      max_error = std::max(max_error, std::abs(EvaluatePolynomial(invpol, theta[i]) - rho[i]));
    }
    for (size_t i = 0; i < check_rho.size(); ++i) {
      max_error = std::max(max_error,
                           std::abs(EvaluatePolynomial(invpol, check_theta[i]) - check_rho[i]));
    }
    if (max_error < best_error) {
      best_error = max_error;
      model.invpol = invpol;
    }
    if (max_error < kRoundTripTolerancePx) break;
  }
  return model;
}

absl::Status WriteOpenCvFisheyeYaml(const KannalaBrandtModel& model, const std::filesystem::path& path) {
  if (!(model.fx > 0.0 && model.fy > 0.0 && model.width > 0 && model.height > 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("refusing to write an incomplete fisheye model to '", path.string(), "'"));
  }
  std::error_code error;
  if (std::filesystem::is_directory(path, error)) {
    return absl::PermissionDeniedError(absl::StrCat("cannot write '", path.string(), "': it is a directory"));
  }
  // ReadOpenCvFisheyeYaml's layout; OpenCV's pixel convention (first pixel's centre at 0).
  const cv::Matx33d camera(model.fx, 0.0, model.cx - 0.5, 0.0, model.fy, model.cy - 0.5, 0.0, 0.0, 1.0);
  const cv::Mat dist = (cv::Mat_<double>(4, 1) << model.k[0], model.k[1], model.k[2], model.k[3]);
  const cv::Mat resolution = (cv::Mat_<int>(2, 1) << model.width, model.height);
  try {
    cv::FileStorage storage(path.string(), cv::FileStorage::WRITE);
    if (!storage.isOpened()) {
      return absl::PermissionDeniedError(absl::StrCat("cannot open '", path.string(), "' for writing"));
    }
    storage << "camera_matrix" << cv::Mat(camera);
    storage << "dist_coeffs" << dist;
    storage << "resolution" << resolution;
    storage.release();
  } catch (const cv::Exception& e) {
    return absl::PermissionDeniedError(absl::StrCat("cannot write '", path.string(), "': ", e.what()));
  }
  return absl::OkStatus();
}

}  // namespace excaview::calib
