// The RGB-D sensor on the arm: what it is, where it sits, what one of its frames holds, and the
// pinhole geometry that turns a pixel and its depth into a point (seed 000 Eq. 12-13).
//
// Frames:
// - `sensor`: the optical frame of the depth camera (x right, y down, z forward), the same
//   convention as every calib::CameraModel. Depth is z_D, the distance along +z (not along the
//   ray), as depth cameras report it.
// - the sensor is bolted to one URDF link (`link`, by default the ZX200's arm_link), placed by
//   `link_from_sensor`; forward kinematics gives `upper_from_link`, so
//   `upper_from_sensor = upper_from_link * link_from_sensor`.
//
// The colour image is registered to the depth image: same size, same intrinsics, same pose
// (what a sensor's on-board depth-to-colour alignment delivers). A sensor whose colour camera
// is not aligned must be registered before its frames reach this module.
#pragma once

#include <filesystem>

#include <cstdint>
#include <string>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "calib/pinhole_model.h"
#include "scene/machine_model.h"

namespace excaview::scene {

// Depth pixels are millimetres in a uint16; 0 means "no return".
constexpr double kDepthUnitM = 0.001;

// How a depth image becomes a grid mesh (scene/depth_mesh.h) and how long a mesh stays valid
// (scene/rgbd_updater.h).
struct DepthMeshOptions {
  // Grid vertices every `step` pixels in both directions (1 = every pixel).
  int step = 2;
  // A triangle is dropped when the depths of its corners differ by more than
  //   jump_abs_m + jump_rel_per_px * step * min_corner_depth.
  // The relative part grows with range and grid spacing because the depth difference between
  // neighbours on a slanted surface does (about z * step / f * tan(slant)); the absolute part
  // absorbs depth noise at short range.
  double jump_abs_m = 0.05;
  double jump_rel_per_px = 0.01;
  // A depth frame whose capture time differs from its joint angles' by more than this is
  // rejected: the sensor pose from forward kinematics would not be where the depth was taken.
  double max_joint_skew_s = 0.04;
  // The last good mesh is kept through failed frames for this long after its capture, then
  // dropped (see DepthMeshUpdater).
  double keep_s = 1.0;
};

struct RgbdSensor {
  std::string id = "arm";
  // The URDF link the sensor is fixed to and its pose there (rig file key: `arm_from_sensor`).
  std::string link = "arm_link";
  Eigen::Isometry3d link_from_sensor = Eigen::Isometry3d::Identity();
  // Depth and registered colour share these. Default: 640 x 480, principal point at the centre,
  // 457 px focal length (70 degrees across, 55 degrees down), a common depth camera's optics.
  calib::PinholeModel intrinsics{457.0, 457.0, 320.0, 240.0, 640, 480};
  double rate_hz = 15.0;
  // Returns outside [min_depth_m, max_depth_m] are treated as no return.
  double min_depth_m = 0.3;
  double max_depth_m = 10.0;
  DepthMeshOptions mesh;
};

// One frame of the sensor: depth (CV_16UC1, millimetres, 0 = no return) and the registered
// colour (CV_8UC3, RGB), both at the intrinsics' size, captured at `capture_us` (microseconds
// on the machine's clock, the clock the joint angles are stamped with).
struct RgbdFrame {
  cv::Mat depth_mm;
  cv::Mat rgb;
  std::int64_t capture_us = 0;
};

// Seed 000 Eq. 13: the point in the sensor frame seen at continuous pixel (u, v) (pixel centres
// at +0.5) with depth z_D along the optical axis.
inline Eigen::Vector3d SensorFromPixelDepth(const calib::PinholeModel& intrinsics, const Eigen::Vector2d& pixel,
                                            double depth_m) {
  return Eigen::Vector3d((pixel.x() - intrinsics.cx) / intrinsics.fx * depth_m,
                         (pixel.y() - intrinsics.cy) / intrinsics.fy * depth_m, depth_m);
}

// Seed 000 Eq. 12, the other way: pixel and depth of a point in the sensor frame; false for a
// point not in front of the sensor.
inline bool PixelDepthFromSensor(const calib::PinholeModel& intrinsics, const Eigen::Vector3d& point_in_sensor,
                                 Eigen::Vector2d* pixel, double* depth_m) {
  if (!intrinsics.ImgFromCam(point_in_sensor, pixel)) return false;
  *depth_m = point_in_sensor.z();
  return true;
}

// Checks a sensor description: positive intrinsics, 0 < min_depth < max_depth <= 65.535 m (what
// a uint16 in millimetres holds), rate > 0, mesh options in range. Messages name the field.
absl::Status ValidateRgbdSensor(const RgbdSensor& sensor);

// Checks a frame against its sensor: types, sizes equal to the intrinsics' (messages give both).
absl::Status ValidateRgbdFrame(const RgbdSensor& sensor, const RgbdFrame& frame);

// Reads a frame from files: `depth_path` a single-channel 16-bit image (PNG, TIFF) in
// millimetres, `colour_path` (empty: a uniform grey) any colour image. Errors name the file:
// NotFound for a missing one, InvalidArgument for the wrong type or a size other than the
// sensor's.
absl::StatusOr<RgbdFrame> ReadRgbdFiles(const RgbdSensor& sensor, const std::filesystem::path& depth_path,
                                        const std::filesystem::path& colour_path);

// `upper_from_sensor` at `angles` (validated ones; see MachineModel::Validate): forward
// kinematics to the sensor's link, then the mounting. NotFound if the machine has no such link.
absl::StatusOr<Eigen::Isometry3d> UpperFromSensor(const MachineModel& machine, const RgbdSensor& sensor,
                                                  const JointAngles& angles);

}  // namespace excaview::scene
