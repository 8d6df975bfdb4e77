#include "calib/hand_eye.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>

#include <Eigen/SVD>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "calib/csv_rows.h"
#include "calib/camera_model.h"
#include "calib/ground_pose.h"
#include "calib/yaml_fields.h"

namespace excaview::calib {
namespace {

using yaml_fields::Get;
using yaml_fields::Unknown;
using yaml_fields::Where;

constexpr double kDeg = M_PI / 180.0;

// A marker is an outlier when one of its corners is off by more than this many times the median
// corner residual and by more than kOutlierFloorPx (the floor keeps exact data from losing
// markers to rounding); the rule of the ground-marker extrinsics.
constexpr double kOutlierFactor = 5.0;
constexpr double kOutlierFloorPx = 1.5;

absl::StatusOr<int> GridCount(const std::filesystem::path& file, const YAML::Node& grid, const std::string& key) {
  auto value = Get<int>(file, grid, key, "the grid");
  if (!value.ok()) return value.status();
  if (*value < 1 || *value > 1000) {
    return absl::InvalidArgumentError(absl::StrCat(Where(file, grid[key]), ": '", key, "' must be 1 to 1000"));
  }
  return *value;
}

absl::StatusOr<double> GridLength(const std::filesystem::path& file, const YAML::Node& grid, const std::string& key,
                                  bool may_be_zero) {
  auto value = Get<double>(file, grid, key, "the grid");
  if (!value.ok()) return value.status();
  if (!std::isfinite(*value) || *value < 0.0 || (*value == 0.0 && !may_be_zero)) {
    return absl::InvalidArgumentError(absl::StrCat(Where(file, grid[key]), ": '", key, "' must be a ",
                                                   may_be_zero ? "non-negative" : "positive", " number (metres)"));
  }
  return *value;
}

// Levenberg-Marquardt on X = link_from_sensor and Z = base_from_board, each perturbed on the left
// by a rotation vector and a translation: x' = (Exp(w) R, t + v). The Jacobian is by central
// differences: 12 columns over a few thousand residuals is cheap, and it cannot drift from the
// residual the way a hand-derived one can.
struct Refinement {
  const PinholeModel& k;
  const std::vector<const HandEyeView*>& views;

  // Residuals in pixels, two per corner; false if a corner falls behind the sensor.
  bool Residuals(const Eigen::Isometry3d& x, const Eigen::Isometry3d& z, Eigen::VectorXd* r) const {
    int n = 0;
    for (const HandEyeView* v : views) n += static_cast<int>(v->pixels.size());
    r->resize(2 * n);
    const Eigen::Isometry3d sensor_from_link = x.inverse();
    int row = 0;
    for (const HandEyeView* v : views) {
      const Eigen::Isometry3d sensor_from_board = sensor_from_link * v->base_from_link.inverse() * z;
      for (size_t c = 0; c < v->pixels.size(); ++c) {
        Eigen::Vector2d projected;
        if (!k.ImgFromCam(sensor_from_board * v->board_points[c], &projected)) return false;
        r->segment<2>(row) = projected - v->pixels[c];
        row += 2;
      }
    }
    return true;
  }

  static Eigen::Isometry3d Perturbed(const Eigen::Isometry3d& t, const Eigen::Matrix<double, 6, 1>& d) {
    Eigen::Isometry3d out = t;
    const double angle = d.head<3>().norm();
    if (angle > 0.0) out.linear() = Eigen::AngleAxisd(angle, d.head<3>() / angle).toRotationMatrix() * t.linear();
    out.translation() += d.tail<3>();
    return out;
  }

  // Returns the number of accepted steps.
  int Run(Eigen::Isometry3d* x, Eigen::Isometry3d* z) const {
    using Vector12 = Eigen::Matrix<double, 12, 1>;
    auto apply = [](const Eigen::Isometry3d& x0, const Eigen::Isometry3d& z0, const Vector12& d, Eigen::Isometry3d* x1,
                    Eigen::Isometry3d* z1) {
      *x1 = Perturbed(x0, d.head<6>());
      *z1 = Perturbed(z0, d.tail<6>());
    };
    Eigen::VectorXd r;
    if (!Residuals(*x, *z, &r)) return 0;
    double cost = r.squaredNorm();
    double damping = 1e-3;
    int accepted = 0;
    for (int iteration = 0; iteration < 100; ++iteration) {
      Eigen::MatrixXd jacobian(r.size(), 12);
      constexpr double kStep = 1e-6;  // radians and metres: well above rounding, far below the answer's scale
      for (int p = 0; p < 12; ++p) {
        Vector12 d = Vector12::Zero();
        d(p) = kStep;
        Eigen::Isometry3d xp, zp, xm, zm;
        apply(*x, *z, d, &xp, &zp);
        apply(*x, *z, -d, &xm, &zm);
        Eigen::VectorXd rp, rm;
        if (!Residuals(xp, zp, &rp) || !Residuals(xm, zm, &rm)) return accepted;
        jacobian.col(p) = (rp - rm) / (2.0 * kStep);
      }
      const Eigen::Matrix<double, 12, 12> jtj = jacobian.transpose() * jacobian;
      const Vector12 jtr = jacobian.transpose() * r;
      bool improved = false;
      for (int attempt = 0; attempt < 12; ++attempt) {
        Eigen::Matrix<double, 12, 12> a = jtj;
        a.diagonal() += damping * jtj.diagonal().cwiseMax(1e-12);
        const Vector12 delta = a.ldlt().solve(-jtr);
        Eigen::Isometry3d xc, zc;
        apply(*x, *z, delta, &xc, &zc);
        Eigen::VectorXd rc;
        if (Residuals(xc, zc, &rc) && rc.squaredNorm() < cost) {
          const double previous = cost;
          *x = xc;
          *z = zc;
          r = rc;
          cost = rc.squaredNorm();
          damping = std::max(damping / 10.0, 1e-12);
          improved = true;
          ++accepted;
          if (previous - cost <= 1e-12 * previous) return accepted;
          break;
        }
        damping *= 10.0;
      }
      if (!improved) break;
    }
    return accepted;
  }
};

Eigen::Isometry3d FromCv(const cv::Mat& rotation, const cv::Mat& translation) {
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  cv::cv2eigen(rotation, r);
  cv::cv2eigen(translation, t);
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  // OpenCV's Kronecker-product solutions are orthonormal only to their rounding; re-orthonormalise
  // so that the inverses below are exact.
  out.linear() = Eigen::Quaterniond(r).normalized().toRotationMatrix();
  out.translation() = t;
  return out;
}

double Rms(const Eigen::VectorXd& r) { return r.size() == 0 ? 0.0 : std::sqrt(r.squaredNorm() / (r.size() / 2)); }

}  // namespace

MarkerBoard MakeGridBoard(const ArucoDictionary& dictionary, int markers_x, int markers_y, double marker_size_m,
                          double separation_m, int first_id) {
  MarkerBoard board;
  board.dictionary = dictionary;
  const double pitch = marker_size_m + separation_m;
  int id = first_id;
  for (int row = 0; row < markers_y; ++row) {
    for (int col = 0; col < markers_x; ++col) {
      GroundMarker m;
      m.id = id++;
      m.center = Eigen::Vector2d((col - 0.5 * (markers_x - 1)) * pitch, (0.5 * (markers_y - 1) - row) * pitch);
      m.size_m = marker_size_m;
      board.markers.push_back(m);
    }
  }
  return board;
}

absl::StatusOr<MarkerBoard> ReadMarkerBoard(const std::filesystem::path& path) {
  auto root = yaml_fields::LoadMap(path);
  if (!root.ok()) return root.status();
  if (!(*root)["grid"]) return ReadMarkerLayout(path);  // a layout of markers on the board's plane

  if (auto s = Unknown(path, *root, {"dictionary", "grid"}, "the board"); !s.ok()) return s;
  auto dict_name = Get<std::string>(path, *root, "dictionary", "the board");
  if (!dict_name.ok()) return dict_name.status();
  auto dict = ArucoDictionaryFromName(*dict_name);
  if (!dict.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, (*root)["dictionary"]), ": ", dict.status().message()));
  }
  const YAML::Node grid = (*root)["grid"];
  if (!grid.IsMap()) {
    return absl::InvalidArgumentError(absl::StrCat(
        Where(path, grid), ": 'grid' must be a map {markers_x, markers_y, marker_size_m, separation_m[, first_id]}"));
  }
  if (auto s = Unknown(path, grid, {"markers_x", "markers_y", "marker_size_m", "separation_m", "first_id"}, "the grid");
      !s.ok()) {
    return s;
  }
  auto nx = GridCount(path, grid, "markers_x");
  if (!nx.ok()) return nx.status();
  auto ny = GridCount(path, grid, "markers_y");
  if (!ny.ok()) return ny.status();
  auto size = GridLength(path, grid, "marker_size_m", false);
  if (!size.ok()) return size.status();
  auto separation = GridLength(path, grid, "separation_m", true);
  if (!separation.ok()) return separation.status();
  int first_id = 0;
  if (grid["first_id"]) {
    auto first = Get<int>(path, grid, "first_id", "the grid");
    if (!first.ok()) return first.status();
    first_id = *first;
  }
  const long long last_id = static_cast<long long>(first_id) + static_cast<long long>(*nx) * *ny - 1;
  if (first_id < 0 || last_id >= dict->size) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, grid), ": the grid's ids ", first_id, " to ", last_id,
                                                   " are not all in ", dict->name, " (ids 0 to ", dict->size - 1, ")"));
  }
  MarkerBoard board = MakeGridBoard(*dict, *nx, *ny, *size, *separation, first_id);
  board.path = path;
  const int line = grid.Mark().line + 1;
  for (GroundMarker& m : board.markers) m.line = line;
  return board;
}

absl::StatusOr<std::vector<ArmPose>> ReadArmPosesCsv(const std::filesystem::path& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open '", path.string(), "'"));
  const auto at = [&path](int line, absl::string_view message) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ":", line, ": ", message));
  };
  const std::filesystem::path folder = path.parent_path();

  struct Column {
    std::string joint;
    double scale = 1.0;  // to radians
  };
  std::vector<Column> columns;
  std::vector<ArmPose> poses;
  for (CsvRows rows(in); rows.Next();) {
    const int number = rows.number();
    const absl::string_view line = rows.line();
    const std::vector<absl::string_view>& fields = rows.fields();
    if (columns.empty()) {
      if (fields.size() < 2 || fields[0] != "image") {
        return at(number, absl::StrCat("expected the header 'image,JOINT,...' (e.g. "
                                       "'image,swing_joint,boom_joint,arm_joint,bucket_joint'), found '",
                                       line, "'"));
      }
      std::set<std::string> seen;
      for (size_t i = 1; i < fields.size(); ++i) {
        Column c;
        absl::string_view name = fields[i];
        if (absl::ConsumeSuffix(&name, "_deg")) c.scale = kDeg;
        c.joint = std::string(name);
        if (c.joint.empty()) return at(number, absl::StrCat("header column ", i + 1, " is empty"));
        if (!seen.insert(c.joint).second) return at(number, absl::StrCat("joint '", c.joint, "' appears twice"));
        columns.push_back(c);
      }
      continue;
    }
    if (fields.size() != columns.size() + 1) {
      return at(number, absl::StrCat("expected ", columns.size() + 1, " comma-separated fields (the image and ",
                                     columns.size(), " joint angles), found ", fields.size()));
    }
    if (fields[0].empty()) return at(number, "the image is empty");
    ArmPose pose;
    pose.line = number;
    const std::filesystem::path image{std::string(fields[0])};
    pose.image = image.is_absolute() ? image : folder / image;
    for (size_t i = 0; i < columns.size(); ++i) {
      const absl::string_view field = fields[i + 1];
      double value = 0.0;
      if (!absl::SimpleAtod(field, &value) || !std::isfinite(value)) {
        return at(number, absl::StrCat("column ", columns[i].joint, ": '", field, "' is not a finite number"));
      }
      pose.joints[columns[i].joint] = value * columns[i].scale;
    }
    poses.push_back(std::move(pose));
  }
  if (in.bad()) return absl::DataLossError(absl::StrCat("error reading '", path.string(), "'"));
  if (columns.empty()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": no header (the file has no data)"));
  if (poses.empty()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": no poses after the header"));
  return poses;
}

int AddBoardCorners(const MarkerBoard& board, const std::vector<DetectedMarker>& detected, HandEyeView* view) {
  int added = 0;
  for (const DetectedMarker& d : detected) {
    const GroundMarker* m = board.Find(d.id);
    if (m == nullptr) continue;
    const std::array<Eigen::Vector3d, 4> corners = MarkerCornersInBase(*m);
    for (int k = 0; k < 4; ++k) {
      view->board_points.push_back(corners[k]);
      view->pixels.push_back(d.corners[k]);
    }
    view->marker_ids.push_back(d.id);
    added += 4;
  }
  return added;
}

double RelativeRotationAxisSpreadDeg(const std::vector<Eigen::Isometry3d>& base_from_links, double min_rotation_deg) {
  std::vector<Eigen::Vector3d> axes;
  for (size_t i = 0; i < base_from_links.size(); ++i) {
    for (size_t j = i + 1; j < base_from_links.size(); ++j) {
      const Eigen::AngleAxisd motion(base_from_links[i].linear().transpose() * base_from_links[j].linear());
      if (motion.angle() >= min_rotation_deg * kDeg) axes.push_back(motion.axis());
    }
  }
  if (axes.size() < 2) return -1.0;
  double spread = 0.0;
  for (size_t a = 0; a < axes.size(); ++a) {
    for (size_t b = a + 1; b < axes.size(); ++b) {
      // An axis and its opposite are the same line: compare |cos|, by atan2 for accuracy near 0.
      const double angle = std::atan2(axes[a].cross(axes[b]).norm(), std::abs(axes[a].dot(axes[b])));
      spread = std::max(spread, angle / kDeg);
    }
  }
  return spread;
}

absl::StatusOr<HandEyeResult> SolveHandEye(const PinholeModel& intrinsics, const std::vector<HandEyeView>& views,
                                           const HandEyeOptions& options) {
  HandEyeResult result;
  const CameraModel camera(intrinsics);
  std::vector<const HandEyeView*> used;
  std::vector<Eigen::Isometry3d> sensor_from_boards;
  std::vector<std::string> skipped;
  for (const HandEyeView& v : views) {
    HandEyeViewResult vr;
    vr.name = v.name;
    vr.corners = static_cast<int>(v.pixels.size());
    if (v.board_points.size() != v.pixels.size()) {
      return absl::InvalidArgumentError(absl::StrCat(v.name, ": ", v.board_points.size(), " board points but ",
                                                     v.pixels.size(), " pixels"));
    }
    if (!v.base_from_link.matrix().allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(v.name, ": the link pose is not finite"));
    }
    if (!v.unusable.empty()) {
      vr.skipped = v.unusable;
    } else if (vr.corners < options.min_corners) {
      vr.skipped = absl::StrCat(vr.corners, " board corners, at least ", options.min_corners, " are needed");
    } else {
      auto pose = SolveCameraPose(camera, v.board_points, v.pixels);
      if (!pose.ok()) {
        vr.skipped = absl::StrCat("no board pose: ", pose.status().message());
      } else {
        used.push_back(&v);
        sensor_from_boards.push_back(pose->world_from_cam.inverse());
        vr.used = true;
      }
    }
    if (!vr.used) {
      skipped.push_back(absl::StrCat(v.name, ": ", vr.skipped));
      result.warnings.push_back(absl::StrCat(v.name, ": skipped: ", vr.skipped));
    }
    result.views.push_back(vr);
  }
  result.views_used = static_cast<int>(used.size());
  if (used.size() < 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "only ", used.size(), " of the ", views.size(), " views are usable, at least 3 are needed",
        skipped.empty() ? "" : absl::StrCat(" (", absl::StrJoin(skipped, "; "), ")")));
  }
  if (static_cast<int>(used.size()) < options.recommended_views) {
    result.warnings.push_back(absl::StrCat("only ", used.size(), " usable poses; ", options.recommended_views,
                                           " or more (better 10, spread over swing, boom and arm) make the answer "
                                           "trustworthy"));
  }
  std::vector<Eigen::Isometry3d> base_from_links;
  for (const HandEyeView* v : used) base_from_links.push_back(v->base_from_link);
  const double spread = RelativeRotationAxisSpreadDeg(base_from_links, options.min_relative_rotation_deg);
  result.motion_axis_spread_deg = std::max(0.0, spread);
  if (spread < 0.0) {
    result.warnings.push_back(absl::StrFormat(
        "degenerate motion: fewer than two pairs of poses turn the link by %g degrees or more; the sensor's pose "
        "on the link is not determined", options.min_relative_rotation_deg));
  } else if (spread < options.one_axis_deg) {
    result.warnings.push_back(absl::StrFormat(
        "degenerate motion: every relative rotation of the link is about one axis (within %.2f degrees); the "
        "sensor's position along that axis is not determined. Boom, arm and bucket all turn about parallel "
        "axes: add poses at other swing angles",
        spread));
  }

  // The start: OpenCV solves A X = Z B with A = cam_from_world (sensor_from_board),
  // B = gripper_from_base (link_from_base); it returns world_from_base (board_from_base) and
  // cam_from_gripper (sensor_from_link).
  std::vector<cv::Mat> r_world2cam, t_world2cam, r_base2gripper, t_base2gripper;
  // Fresh matrices for every entry: eigen2cv writes into a matrix of the right size in place.
  const auto append = [](const Eigen::Isometry3d& t, std::vector<cv::Mat>* rotations, std::vector<cv::Mat>* translations) {
    cv::Mat r, v;
    cv::eigen2cv(Eigen::Matrix3d(t.linear()), r);
    cv::eigen2cv(Eigen::Vector3d(t.translation()), v);
    rotations->push_back(r);
    translations->push_back(v);
  };
  for (size_t i = 0; i < used.size(); ++i) {
    append(sensor_from_boards[i], &r_world2cam, &t_world2cam);
    append(used[i]->base_from_link.inverse(), &r_base2gripper, &t_base2gripper);
  }
  const Refinement refinement{intrinsics, used};
  double best_cost = std::numeric_limits<double>::infinity();
  // Keeps the candidate start with the smallest reprojection error; a start that puts a corner
  // behind the sensor has none (infinite cost) and is kept only while there is nothing else.
  const auto consider = [&](const char* name, const Eigen::Isometry3d& x, const Eigen::Isometry3d& z) {
    Eigen::VectorXd r;
    const double cost = refinement.Residuals(x, z, &r) ? r.squaredNorm() : std::numeric_limits<double>::infinity();
    if (cost < best_cost || result.start_method.empty()) {
      best_cost = cost;
      result.start_link_from_sensor = x;
      result.start_base_from_board = z;
      result.start_method = name;
      result.start_rms_px = std::isfinite(cost) ? Rms(r) : std::numeric_limits<double>::infinity();
    }
  };
  for (const auto& [name, method] : {std::pair{"shah", cv::CALIB_ROBOT_WORLD_HAND_EYE_SHAH},
                                     std::pair{"li", cv::CALIB_ROBOT_WORLD_HAND_EYE_LI}}) {
    cv::Mat r_base2world, t_base2world, r_gripper2cam, t_gripper2cam;
    try {
      cv::calibrateRobotWorldHandEye(r_world2cam, t_world2cam, r_base2gripper, t_base2gripper, r_base2world,
                                     t_base2world, r_gripper2cam, t_gripper2cam, method);
    } catch (const cv::Exception&) {
      continue;
    }
    if (r_base2world.empty() || r_gripper2cam.empty()) continue;
    const Eigen::Isometry3d x = FromCv(r_gripper2cam, t_gripper2cam).inverse();
    const Eigen::Isometry3d z = FromCv(r_base2world, t_base2world).inverse();
    if (!x.matrix().allFinite() || !z.matrix().allFinite()) continue;
    consider(name, x, z);
  }
  if (options.link_from_sensor_guess) {
    // Z from every view's B_i X A_i: the rotations averaged by their chordal mean, the
    // translations by their mean.
    const Eigen::Isometry3d& x = *options.link_from_sensor_guess;
    Eigen::Matrix3d rotation_sum = Eigen::Matrix3d::Zero();
    Eigen::Vector3d translation_sum = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < used.size(); ++i) {
      const Eigen::Isometry3d z = used[i]->base_from_link * x * sensor_from_boards[i];
      rotation_sum += z.linear();
      translation_sum += z.translation();
    }
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(rotation_sum, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
    d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
    Eigen::Isometry3d z = Eigen::Isometry3d::Identity();
    z.linear() = svd.matrixU() * d * svd.matrixV().transpose();
    z.translation() = translation_sum / static_cast<double>(used.size());
    consider("guess", x, z);
  }
  if (result.start_method.empty()) {
    return absl::InvalidArgumentError(
        "OpenCV's robot-world/hand-eye solvers found no start for these poses (degenerate motion?) and no guess "
        "of the sensor's mounting was given");
  }
  if (!std::isfinite(best_cost)) {
    return absl::InvalidArgumentError(
        "the linear start puts board corners behind the sensor: the poses do not fit one sensor mounting (wrong "
        "joint angles for an image, or the board moved between images)");
  }

  Eigen::Isometry3d x = result.start_link_from_sensor, z = result.start_base_from_board;
  refinement.Run(&x, &z);

  // One round of outlier removal by marker: a corner misplaced by a partial occlusion spoils its
  // whole marker.
  std::vector<HandEyeView> kept_views;
  std::vector<const HandEyeView*> final_views = used;
  {
    Eigen::VectorXd r;
    refinement.Residuals(x, z, &r);
    std::vector<double> corner_px(r.size() / 2);
    for (size_t i = 0; i < corner_px.size(); ++i) corner_px[i] = r.segment<2>(2 * i).norm();
    std::vector<double> sorted = corner_px;
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double limit = std::max(kOutlierFloorPx, kOutlierFactor * sorted[sorted.size() / 2]);
    kept_views.reserve(used.size());
    std::vector<int> view_index;  // into result.views, per used view
    for (size_t i = 0; i < result.views.size(); ++i) {
      if (result.views[i].used) view_index.push_back(static_cast<int>(i));
    }
    bool any = false;
    size_t offset = 0;
    for (size_t u = 0; u < used.size(); ++u) {
      const HandEyeView& v = *used[u];
      HandEyeView kept = v;
      kept.board_points.clear();
      kept.pixels.clear();
      kept.marker_ids.clear();
      std::vector<int> dropped;
      const bool grouped = v.marker_ids.size() * 4 == v.pixels.size();
      for (size_t c = 0; c < v.pixels.size(); c += grouped ? 4 : v.pixels.size()) {
        const size_t n = grouped ? 4 : v.pixels.size();
        double worst = 0.0;
        for (size_t k = 0; k < n; ++k) worst = std::max(worst, corner_px[offset + c + k]);
        if (grouped && worst > limit) {
          dropped.push_back(v.marker_ids[c / 4]);
          continue;
        }
        for (size_t k = 0; k < n; ++k) {
          kept.board_points.push_back(v.board_points[c + k]);
          kept.pixels.push_back(v.pixels[c + k]);
        }
        if (grouped) kept.marker_ids.push_back(v.marker_ids[c / 4]);
      }
      offset += v.pixels.size();
      if (!dropped.empty() && static_cast<int>(kept.pixels.size()) >= options.min_corners) {
        result.views[view_index[u]].dropped = dropped;
        any = true;
      } else {
        kept = v;
      }
      kept_views.push_back(std::move(kept));
    }
    if (any) {
      final_views.clear();
      for (const HandEyeView& v : kept_views) final_views.push_back(&v);
      const Refinement again{intrinsics, final_views};
      again.Run(&x, &z);
    }
  }
  result.link_from_sensor = x;
  result.base_from_board = z;

  double sum = 0.0;
  int used_index = 0;
  for (HandEyeViewResult& vr : result.views) {
    if (!vr.used) continue;
    const HandEyeView* v = final_views[used_index++];
    vr.corners = static_cast<int>(v->pixels.size());
    const Eigen::Isometry3d sensor_from_board = x.inverse() * v->base_from_link.inverse() * z;
    double view_sum = 0.0;
    for (size_t c = 0; c < v->pixels.size(); ++c) {
      Eigen::Vector2d projected;
      double e = std::numeric_limits<double>::infinity();
      if (intrinsics.ImgFromCam(sensor_from_board * v->board_points[c], &projected)) e = (projected - v->pixels[c]).norm();
      view_sum += e * e;
      vr.max_px = std::max(vr.max_px, e);
    }
    vr.rms_px = std::sqrt(view_sum / v->pixels.size());
    sum += view_sum;
    result.corners += static_cast<int>(v->pixels.size());
    result.max_px = std::max(result.max_px, vr.max_px);
  }
  result.rms_px = std::sqrt(sum / result.corners);
  return result;
}

}  // namespace excaview::calib
