#include "calib/aruco_detect.h"

#include <algorithm>
#include <cmath>
#include <map>

#include <opencv2/aruco.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace excaview::calib {
namespace {

struct NamedDictionary {
  const char* name;
  cv::aruco::PREDEFINED_DICTIONARY_NAME id;
};

constexpr NamedDictionary kDictionaries[] = {
    {"DICT_4X4_50", cv::aruco::DICT_4X4_50},       {"DICT_4X4_100", cv::aruco::DICT_4X4_100},
    {"DICT_4X4_250", cv::aruco::DICT_4X4_250},     {"DICT_4X4_1000", cv::aruco::DICT_4X4_1000},
    {"DICT_5X5_50", cv::aruco::DICT_5X5_50},       {"DICT_5X5_100", cv::aruco::DICT_5X5_100},
    {"DICT_5X5_250", cv::aruco::DICT_5X5_250},     {"DICT_5X5_1000", cv::aruco::DICT_5X5_1000},
    {"DICT_6X6_50", cv::aruco::DICT_6X6_50},       {"DICT_6X6_100", cv::aruco::DICT_6X6_100},
    {"DICT_6X6_250", cv::aruco::DICT_6X6_250},     {"DICT_6X6_1000", cv::aruco::DICT_6X6_1000},
    {"DICT_7X7_50", cv::aruco::DICT_7X7_50},       {"DICT_7X7_100", cv::aruco::DICT_7X7_100},
    {"DICT_7X7_250", cv::aruco::DICT_7X7_250},     {"DICT_7X7_1000", cv::aruco::DICT_7X7_1000},
    {"DICT_ARUCO_ORIGINAL", cv::aruco::DICT_ARUCO_ORIGINAL},
    {"DICT_APRILTAG_16h5", cv::aruco::DICT_APRILTAG_16h5},
    {"DICT_APRILTAG_25h9", cv::aruco::DICT_APRILTAG_25h9},
    {"DICT_APRILTAG_36h10", cv::aruco::DICT_APRILTAG_36h10},
    {"DICT_APRILTAG_36h11", cv::aruco::DICT_APRILTAG_36h11},
};

}  // namespace

absl::StatusOr<ArucoDictionary> ArucoDictionaryFromName(const std::string& name) {
  for (const NamedDictionary& d : kDictionaries) {
    if (name != d.name) continue;
    const cv::Ptr<cv::aruco::Dictionary> dict = cv::aruco::getPredefinedDictionary(d.id);
    return ArucoDictionary{d.name, static_cast<int>(d.id), dict->bytesList.rows, dict->markerSize};
  }
  std::vector<std::string> names;
  for (const NamedDictionary& d : kDictionaries) names.push_back(d.name);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown ArUco dictionary '", name, "'; one of ", absl::StrJoin(names, ", ")));
}

absl::StatusOr<std::vector<DetectedMarker>> DetectArucoMarkers(const cv::Mat& image,
                                                               const ArucoDictionary& dictionary) {
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    return absl::InvalidArgumentError("marker detection needs an 8-bit grey or colour image");
  }
  cv::Mat grey;
  if (image.channels() == 3) cv::cvtColor(image, grey, cv::COLOR_RGB2GRAY);
  else grey = image;

  const cv::Ptr<cv::aruco::Dictionary> dict =
      cv::aruco::getPredefinedDictionary(static_cast<cv::aruco::PREDEFINED_DICTIONARY_NAME>(dictionary.opencv_id));
  cv::Ptr<cv::aruco::DetectorParameters> params = cv::aruco::DetectorParameters::create();
  // Corners are refined below, with a window that scales with the marker.
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_NONE;
  // A fisheye bends a large marker's edges slightly; the default 3 % of the perimeter rejects
  // markers near the image circle's rim.
  params->polygonalApproxAccuracyRate = 0.05;
  // Markers far out on the ground are small in a fisheye image.
  params->minMarkerPerimeterRate = 0.02;

  std::vector<std::vector<cv::Point2f>> corners;
  std::vector<int> ids;
  cv::aruco::detectMarkers(grey, dict, corners, ids, params);

  // cornerSubPix with a window of about half a bit: a fixed window that suits a near marker
  // reaches across the code's inner edges of a far one and pulls its corners off by a pixel.
  for (std::vector<cv::Point2f>& quad : corners) {
    double perimeter = 0.0;
    for (int k = 0; k < 4; ++k) perimeter += cv::norm(quad[k] - quad[(k + 1) % 4]);
    const double bit_px = perimeter / 4.0 / (dictionary.bits + 2);
    const int half = std::clamp(static_cast<int>(std::lround(0.5 * bit_px)), 2, 8);
    cv::cornerSubPix(grey, quad, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::MAX_ITER | cv::TermCriteria::EPS, 50, 0.005));
  }

  std::map<int, int> count;
  for (int id : ids) ++count[id];
  std::vector<DetectedMarker> markers;
  for (size_t i = 0; i < ids.size(); ++i) {
    if (count[ids[i]] != 1) continue;
    DetectedMarker m;
    m.id = ids[i];
    // OpenCV puts the first pixel's centre at 0, the project at 0.5.
    for (int k = 0; k < 4; ++k) m.corners[k] = Eigen::Vector2d(corners[i][k].x + 0.5, corners[i][k].y + 0.5);
    markers.push_back(m);
  }
  std::sort(markers.begin(), markers.end(), [](const DetectedMarker& a, const DetectedMarker& b) { return a.id < b.id; });
  return markers;
}

}  // namespace excaview::calib
