// Fisheye extrinsics from ArUco markers lying on the ground around the machine (seed 000
// §3.1.1: a pattern of known size on the ground, seen by several cameras).
//
// What this module promises:
//  - ReadMarkerLayout reads the layout file (docs/CALIBRATION.md, "extrinsics"): the dictionary
//    and each marker's id, side, centre and yaw on the ground in the base frame. The layout
//    defines the world frame: z = 0 is the ground, the z axis the swing axis. Errors name the
//    file and line: unknown keys, missing fields, an id the dictionary does not have, an id
//    twice, a side that is not positive.
//  - MarkerCornersInBase gives a marker's corners in OpenCV's detection order.
//  - SolveMarkerPose turns one camera's detections into `base_from_cam` through
//    SolveCameraPose (bearing vectors, so corners beyond 90 degrees count), with the markers
//    and corners it used. Detected ids that are not in the layout are ignored and listed.
//    A marker whose corners fit far worse than the rest (a corner misplaced by partial
//    occlusion) is dropped once and the pose solved again; the dropped ids are listed.
//  - SeamErrors measures, for every pair of cameras that detected the same marker corner, the
//    distance on the ground (z = 0) between the two cameras' back-projections of that corner.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/statusor.h"
#include "calib/aruco_detect.h"
#include "calib/camera_model.h"
#include "calib/ground_pose.h"

namespace excaview::calib {

struct GroundMarker {
  int id = 0;
  Eigen::Vector2d center = Eigen::Vector2d::Zero();  // base frame, metres
  // The printed marker's rightward direction is (cos yaw, sin yaw) and its upward direction
  // (-sin yaw, cos yaw), seen from above: yaw 0 puts its top edge towards +y.
  double yaw_rad = 0.0;
  double size_m = 0.0;  // side of the black square (the border included, the white margin not)
  int line = 0;         // in the layout file, for messages
};

struct MarkerLayout {
  std::filesystem::path path;
  ArucoDictionary dictionary;
  std::vector<GroundMarker> markers;
  // nullptr when the layout has no marker with this id.
  const GroundMarker* Find(int id) const;
};

absl::StatusOr<MarkerLayout> ReadMarkerLayout(const std::filesystem::path& path);

// Top-left, top-right, bottom-right, bottom-left of the printed marker, on z = 0.
std::array<Eigen::Vector3d, 4> MarkerCornersInBase(const GroundMarker& marker);

struct MarkerPoseResult {
  CameraPoseResult pose;              // pose.world_from_cam is base_from_cam
  std::vector<int> markers_used;      // ids, ascending
  std::vector<int> markers_dropped;   // layout markers left out as outliers
  std::vector<int> ids_not_in_layout; // detected, ignored
  int corners = 0;                    // corners in the final solve
};

// At least `min_corners` corners of layout markers must remain (4 per marker). Errors
// (InvalidArgument): no detection at all, fewer corners than needed, or SolveCameraPose's.
absl::StatusOr<MarkerPoseResult> SolveMarkerPose(const CameraModel& model, const std::vector<DetectedMarker>& detected,
                                                 const MarkerLayout& layout, int min_corners = 8);

struct CameraOnGround {
  const CameraModel* model = nullptr;
  Eigen::Isometry3d base_from_cam = Eigen::Isometry3d::Identity();
  std::vector<DetectedMarker> markers;  // only those used in the pose (see markers_used)
};

struct SeamError {
  int camera_a = 0;  // indices into the cameras given, a < b
  int camera_b = 0;
  int corners = 0;   // corners both detected
  double mean_m = 0.0;
  double max_m = 0.0;
};

// Pairs with at least one shared corner, in order (a, b). A corner whose ray from either camera
// does not reach the ground (points at or above the horizon) is left out.
std::vector<SeamError> SeamErrors(const std::vector<CameraOnGround>& cameras);

}  // namespace excaview::calib
