// Robot-world / hand-eye calibration of a camera bolted to a moving link (the arm RGB-D sensor,
// seed 000 §4.1.1): from N poses of the link in the base frame (forward kinematics) and N
// images of a marker board fixed in the world, the camera's pose on the link and the board's
// pose in the base frame.
//
// Frames and the equation: per pose i, `base_from_link_i` (B_i, forward kinematics) and
// `sensor_from_board_i` (A_i, from the board's corners in the image) are known; the unknowns are
// X = `link_from_sensor` and Z = `base_from_board`, tied by B_i X A_i = Z for every i. (OpenCV
// writes the same as A X = Z B with its own names; see SolveHandEye.)
//
// What this module promises:
//  - ReadMarkerBoard reads a board file: an ArUco grid (dictionary, markers_x, markers_y,
//    marker_size_m, separation_m, first_id) or any layout of markers on a plane in the marker
//    layout's format (calib/ground_markers.h), the plane being the board's x-y plane. Errors name
//    the file and line.
//  - ReadArmPosesCsv reads the poses file: per row an image and the joint angles (radians, or
//    degrees for a column named JOINT_deg). Errors name the file and line.
//  - AddBoardCorners pairs detected marker corners with the board's corners.
//  - SolveHandEye skips views with too few corners (warning), needs 3 usable views (error
//    otherwise), starts from OpenCV's calibrateRobotWorldHandEye (Shah and Li, the better of the
//    two), then minimises the reprojection error of every corner of every view over X and Z
//    together (Levenberg-Marquardt, 12 parameters). A marker one of whose corners then fits far
//    worse than the rest (partly hidden by the bucket) is dropped and the fit repeated once. It
//    warns on fewer than 5 usable views and on
//    motion that cannot determine X: relative rotations of the link all about one axis.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/statusor.h"
#include "calib/aruco_detect.h"
#include "calib/ground_markers.h"
#include "calib/pinhole_model.h"

namespace excaview::calib {

// A board is a marker layout whose plane is the board's: markers' `center` and `yaw` are in the
// board frame's x-y plane (x right, y up as printed, z out of the printed face), their corners
// at MarkerCornersInBase (z = 0 there is the board plane, not the ground).
using MarkerBoard = MarkerLayout;

// Grid boards: markers_x columns by markers_y rows of squares of side marker_size_m, separated
// by separation_m; ids first_id, first_id + 1, ... row by row from the top-left marker as
// printed (OpenCV's GridBoard order); the board frame's origin at the grid's centre.
absl::StatusOr<MarkerBoard> ReadMarkerBoard(const std::filesystem::path& path);
MarkerBoard MakeGridBoard(const ArucoDictionary& dictionary, int markers_x, int markers_y, double marker_size_m,
                          double separation_m, int first_id = 0);

struct ArmPose {
  std::filesystem::path image;             // resolved against the poses file's folder
  std::map<std::string, double> joints;    // radians (metres for prismatic joints)
  int line = 0;                            // in the poses file
};

// CSV: a header `image,JOINT,JOINT,...` (a column JOINT_deg gives that joint in degrees), then
// one pose a line; '#' comments, blank lines, a byte-order mark and CRLF are accepted. At least
// one joint column; joint names are checked against the machine by the caller.
absl::StatusOr<std::vector<ArmPose>> ReadArmPosesCsv(const std::filesystem::path& path);

struct HandEyeView {
  std::string name;  // the image, for messages
  Eigen::Isometry3d base_from_link = Eigen::Isometry3d::Identity();
  std::vector<Eigen::Vector3d> board_points;  // board frame, metres
  std::vector<Eigen::Vector2d> pixels;        // project pixel convention
  // One id per 4 consecutive points (a marker's corners), for dropping a marker as a whole;
  // empty: the points are not grouped and none is dropped.
  std::vector<int> marker_ids;
  // Set when the view has no board corners for a reason the caller knows (no marker found):
  // the view is skipped with this as the reason.
  std::string unusable;
};

// Appends to `view` the board corners (board frame) of every detected marker that is on the
// board, their pixels and the marker ids, in detection order and OpenCV's corner order. Returns
// the number of corners appended; detected ids not on the board are left out.
int AddBoardCorners(const MarkerBoard& board, const std::vector<DetectedMarker>& detected, HandEyeView* view);

struct HandEyeOptions {
  int min_corners = 8;             // a view with fewer is skipped (at least 4)
  int recommended_views = 5;       // fewer usable views give a warning
  // Relative link rotations whose axes all lie within this angle of one another are one-axis
  // motion: the warning. Pairs turning less than min_relative_rotation_deg do not count.
  double one_axis_deg = 5.0;
  double min_relative_rotation_deg = 2.0;
  // A rough link_from_sensor (the rig's current value): a third start next to OpenCV's two, and
  // the only one when the motion is too degenerate for them. The board's start then follows
  // from each view's sensor_from_board.
  std::optional<Eigen::Isometry3d> link_from_sensor_guess;
};

struct HandEyeViewResult {
  std::string name;
  bool used = false;
  std::string skipped;  // why, when not used
  int corners = 0;       // used in the final solve
  std::vector<int> dropped;  // markers left out as outliers
  double rms_px = 0.0;  // with the final X and Z
  double max_px = 0.0;
};

struct HandEyeResult {
  Eigen::Isometry3d link_from_sensor = Eigen::Isometry3d::Identity();  // X
  Eigen::Isometry3d base_from_board = Eigen::Isometry3d::Identity();   // Z
  // The linear start (OpenCV) and its reprojection rms, for the report.
  Eigen::Isometry3d start_link_from_sensor = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d start_base_from_board = Eigen::Isometry3d::Identity();
  std::string start_method;  // "shah", "li" or "guess"
  double start_rms_px = 0.0;
  double rms_px = 0.0;  // over every corner of every used view
  double max_px = 0.0;
  int views_used = 0;
  int corners = 0;
  // The largest angle between the rotation axes of any two relative link motions (degrees); 0
  // when fewer than two pairs turn: small values mean one-axis motion.
  double motion_axis_spread_deg = 0.0;
  std::vector<HandEyeViewResult> views;  // in input order
  std::vector<std::string> warnings;
};

// Errors: fewer than 3 usable views (InvalidArgument, naming each skipped view and why),
// non-finite input, a start that OpenCV cannot compute.
absl::StatusOr<HandEyeResult> SolveHandEye(const PinholeModel& intrinsics, const std::vector<HandEyeView>& views,
                                           const HandEyeOptions& options = {});

// The largest angle (degrees) between the rotation axes of the relative motions
// base_from_link_i^-1 base_from_link_j that turn by at least `min_rotation_deg`; axes are
// compared without their sign. -1 when fewer than two such motions exist.
double RelativeRotationAxisSpreadDeg(const std::vector<Eigen::Isometry3d>& base_from_links, double min_rotation_deg);

}  // namespace excaview::calib
