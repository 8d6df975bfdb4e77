#include "calib/ground_markers.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "calib/yaml_fields.h"

namespace excaview::calib {
namespace {

using yaml_fields::Get;
using yaml_fields::Unknown;
using yaml_fields::Where;

// A marker is an outlier when one of its corners is off by more than this many times the median
// corner residual, and by more than kOutlierFloorPx: the floor keeps exact data (residuals of
// 1e-3 px) from losing markers to rounding.
constexpr double kOutlierFactor = 5.0;
constexpr double kOutlierFloorPx = 1.5;

absl::StatusOr<double> PositiveNumber(const std::filesystem::path& file, const YAML::Node& map, const std::string& key,
                                      const std::string& section) {
  auto value = Get<double>(file, map, key, section);
  if (!value.ok()) return value.status();
  if (!(std::isfinite(*value) && *value > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(file, map[key]), ": '", key, "' in ", section, " must be a positive number"));
  }
  return *value;
}

}  // namespace

const GroundMarker* MarkerLayout::Find(int id) const {
  for (const GroundMarker& m : markers) {
    if (m.id == id) return &m;
  }
  return nullptr;
}

absl::StatusOr<MarkerLayout> ReadMarkerLayout(const std::filesystem::path& path) {
  auto root = yaml_fields::LoadMap(path);
  if (!root.ok()) return root.status();
  if (auto s = Unknown(path, *root, {"dictionary", "size_m", "markers"}, "the layout"); !s.ok()) return s;
  MarkerLayout layout;
  layout.path = path;
  auto dict_name = Get<std::string>(path, *root, "dictionary", "the layout");
  if (!dict_name.ok()) return dict_name.status();
  auto dict = ArucoDictionaryFromName(*dict_name);
  if (!dict.ok()) return absl::InvalidArgumentError(absl::StrCat(Where(path, (*root)["dictionary"]), ": ", dict.status().message()));
  layout.dictionary = *dict;
  double default_size = 0.0;
  if ((*root)["size_m"]) {
    auto size = PositiveNumber(path, *root, "size_m", "the layout");
    if (!size.ok()) return size.status();
    default_size = *size;
  }
  const YAML::Node markers = (*root)["markers"];
  if (!markers || !markers.IsSequence() || markers.size() == 0) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, markers ? markers : *root),
                                                   ": 'markers' must be a non-empty list"));
  }
  std::set<int> seen;
  for (const YAML::Node& node : markers) {
    const std::string section = "a marker";
    if (!node.IsMap()) {
      return absl::InvalidArgumentError(
          absl::StrCat(Where(path, node), ": a marker must be a map {id, center, yaw_deg[, size_m]}"));
    }
    if (auto s = Unknown(path, node, {"id", "center", "yaw_deg", "size_m"}, section); !s.ok()) return s;
    GroundMarker m;
    m.line = node.Mark().line + 1;
    auto id = Get<int>(path, node, "id", section);
    if (!id.ok()) return id.status();
    if (*id < 0 || *id >= layout.dictionary.size) {
      return absl::InvalidArgumentError(absl::StrCat(Where(path, node["id"]), ": marker id ", *id, " is not in ",
                                                     layout.dictionary.name, " (ids 0 to ",
                                                     layout.dictionary.size - 1, ")"));
    }
    if (!seen.insert(*id).second) {
      return absl::InvalidArgumentError(absl::StrCat(Where(path, node["id"]), ": marker id ", *id, " appears twice"));
    }
    m.id = *id;
    auto center = Get<std::vector<double>>(path, node, "center", section);
    if (!center.ok()) return center.status();
    if (center->size() != 2 || !std::isfinite((*center)[0]) || !std::isfinite((*center)[1])) {
      return absl::InvalidArgumentError(
          absl::StrCat(Where(path, node["center"]), ": 'center' needs 2 numbers [x, y] (metres, base frame)"));
    }
    m.center = Eigen::Vector2d((*center)[0], (*center)[1]);
    auto yaw = Get<double>(path, node, "yaw_deg", section);
    if (!yaw.ok()) return yaw.status();
    if (!std::isfinite(*yaw)) {
      return absl::InvalidArgumentError(absl::StrCat(Where(path, node["yaw_deg"]), ": 'yaw_deg' is not a number"));
    }
    m.yaw_rad = *yaw * M_PI / 180.0;
    if (node["size_m"]) {
      auto size = PositiveNumber(path, node, "size_m", section);
      if (!size.ok()) return size.status();
      m.size_m = *size;
    } else if (default_size > 0.0) {
      m.size_m = default_size;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat(Where(path, node), ": marker ", m.id, " has no 'size_m' and the layout gives none"));
    }
    layout.markers.push_back(m);
  }
  return layout;
}

std::array<Eigen::Vector3d, 4> MarkerCornersInBase(const GroundMarker& marker) {
  const Eigen::Vector2d right(std::cos(marker.yaw_rad), std::sin(marker.yaw_rad));
  const Eigen::Vector2d up(-right.y(), right.x());
  const double h = 0.5 * marker.size_m;
  const Eigen::Vector2d local[4] = {{-h, h}, {h, h}, {h, -h}, {-h, -h}};
  std::array<Eigen::Vector3d, 4> corners;
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector2d p = marker.center + local[k].x() * right + local[k].y() * up;
    corners[k] = Eigen::Vector3d(p.x(), p.y(), 0.0);
  }
  return corners;
}

absl::StatusOr<MarkerPoseResult> SolveMarkerPose(const CameraModel& model, const std::vector<DetectedMarker>& detected,
                                                 const MarkerLayout& layout, int min_corners) {
  if (detected.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("no ", layout.dictionary.name, " marker found in the image"));
  }
  MarkerPoseResult result;
  std::vector<const DetectedMarker*> used;
  for (const DetectedMarker& d : detected) {
    if (layout.Find(d.id) == nullptr) result.ids_not_in_layout.push_back(d.id);
    else used.push_back(&d);
  }
  auto too_few = [&](int corners) {
    std::vector<int> ids;
    for (const DetectedMarker* d : used) ids.push_back(d->id);
    return absl::InvalidArgumentError(absl::StrCat(
        "sees ", corners, " corners of layout markers (", ids.empty() ? "none" : absl::StrJoin(ids, ", "),
        result.ids_not_in_layout.empty() ? "" : absl::StrCat("; not in the layout: ", absl::StrJoin(result.ids_not_in_layout, ", ")),
        "), at least ", min_corners, " are needed"));
  };
  auto solve = [&]() -> absl::StatusOr<CameraPoseResult> {
    std::vector<Eigen::Vector3d> world;
    std::vector<Eigen::Vector2d> pixels;
    for (const DetectedMarker* d : used) {
      const std::array<Eigen::Vector3d, 4> corners = MarkerCornersInBase(*layout.Find(d->id));
      for (int k = 0; k < 4; ++k) {
        world.push_back(corners[k]);
        pixels.push_back(d->corners[k]);
      }
    }
    return SolveCameraPose(model, world, pixels);
  };
  if (static_cast<int>(used.size()) * 4 < min_corners) return too_few(static_cast<int>(used.size()) * 4);
  auto pose = solve();
  if (!pose.ok()) return pose.status();

  // One round of outlier removal by marker: a misplaced corner spoils its whole marker.
  std::vector<double> sorted = pose->residuals_px;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double limit = std::max(kOutlierFloorPx, kOutlierFactor * sorted[sorted.size() / 2]);
  std::vector<const DetectedMarker*> kept;
  for (size_t i = 0; i < used.size(); ++i) {
    double worst = 0.0;
    for (int k = 0; k < 4; ++k) worst = std::max(worst, pose->residuals_px[4 * i + k]);
    if (worst > limit) result.markers_dropped.push_back(used[i]->id);
    else kept.push_back(used[i]);
  }
  if (!result.markers_dropped.empty() && static_cast<int>(kept.size()) * 4 >= min_corners) {
    used = kept;
    pose = solve();
    if (!pose.ok()) return pose.status();
  } else {
    result.markers_dropped.clear();
  }
  result.pose = *pose;
  for (const DetectedMarker* d : used) result.markers_used.push_back(d->id);
  result.corners = static_cast<int>(used.size()) * 4;
  return result;
}

std::vector<SeamError> SeamErrors(const std::vector<CameraOnGround>& cameras) {
  // Where each camera's ray through each detected corner meets z = 0; key (marker id, corner).
  std::vector<std::map<std::pair<int, int>, Eigen::Vector2d>> on_ground(cameras.size());
  for (size_t c = 0; c < cameras.size(); ++c) {
    const CameraOnGround& cam = cameras[c];
    for (const DetectedMarker& m : cam.markers) {
      for (int k = 0; k < 4; ++k) {
        const Eigen::Vector3d ray = cam.base_from_cam.linear() * cam.model->CamFromImg(m.corners[k]);
        const Eigen::Vector3d origin = cam.base_from_cam.translation();
        if (ray.z() >= -1e-9) continue;
        const double t = -origin.z() / ray.z();
        if (t <= 0.0) continue;
        on_ground[c][{m.id, k}] = (origin + t * ray).head<2>();
      }
    }
  }
  std::vector<SeamError> seams;
  for (size_t a = 0; a < cameras.size(); ++a) {
    for (size_t b = a + 1; b < cameras.size(); ++b) {
      SeamError seam;
      seam.camera_a = static_cast<int>(a);
      seam.camera_b = static_cast<int>(b);
      double sum = 0.0;
      for (const auto& [key, point] : on_ground[a]) {
        const auto other = on_ground[b].find(key);
        if (other == on_ground[b].end()) continue;
        const double d = (point - other->second).norm();
        sum += d;
        seam.max_m = std::max(seam.max_m, d);
        ++seam.corners;
      }
      if (seam.corners == 0) continue;
      seam.mean_m = sum / seam.corners;
      seams.push_back(seam);
    }
  }
  return seams;
}

}  // namespace excaview::calib
