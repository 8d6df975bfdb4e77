// ArUco markers found in raw camera images, for the calibration procedures.
//
// What this module promises:
//  - ArucoDictionaryFromName maps OpenCV's names ("DICT_4X4_50", ..., "DICT_APRILTAG_36h11")
//    to a dictionary; any other name is an InvalidArgument error listing the accepted ones.
//  - DetectArucoMarkers finds the markers of one dictionary in an 8-bit image (grey or RGB) and
//    returns their four corners refined to sub-pixel accuracy, in the project's pixel convention
//    (pixel centres at +0.5, calib/camera_model.h), in OpenCV's corner order: the printed
//    marker's top-left, top-right, bottom-right, bottom-left. It works on raw fisheye images:
//    markers are small against the lens's curvature, so each one is close to a quadrilateral.
//  - Markers are sorted by id; an id seen twice in one image is dropped (both copies), because
//    which copy is the real one cannot be told.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/statusor.h"

namespace excaview::calib {

struct ArucoDictionary {
  std::string name;        // as OpenCV names it, e.g. DICT_4X4_50
  int opencv_id = 0;       // cv::aruco::PREDEFINED_DICTIONARY_NAME
  int size = 0;            // number of markers: valid ids are 0 .. size - 1
  int bits = 0;            // marker side in bits, without the black border
};

absl::StatusOr<ArucoDictionary> ArucoDictionaryFromName(const std::string& name);

struct DetectedMarker {
  int id = 0;
  std::array<Eigen::Vector2d, 4> corners;  // project pixel convention
};

// `image`: CV_8UC1 or CV_8UC3 (any channel order); anything else is InvalidArgument.
absl::StatusOr<std::vector<DetectedMarker>> DetectArucoMarkers(const cv::Mat& image,
                                                               const ArucoDictionary& dictionary);

}  // namespace excaview::calib
