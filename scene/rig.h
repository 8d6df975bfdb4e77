// The rig file (YAML): which cameras, where they sit on the upper structure, which machine
// model and which dome. Paths inside are relative to the rig file's folder.
//
//   machine:
//     urdf: zx200_description/urdf/zx200.urdf
//     package_dirs: [.]              # folders that contain package folders (package://NAME/)
//     swing_joint: swing_joint
//     occluder_margin_m: 0.10
//   dome: {ground_radius_m: 15, radius_m: 20, target_vertices: 100000}
//   blend: {theta_th_deg: 10}
//   cameras:
//     - id: front
//       model: ocam                  # ocam (calib_results.txt) | opencv_fisheye (YAML) | pinhole
//       file: cameras/front.txt
//       upper_from_cam: {xyz: [1.7, 0.9, 2.9], rpy_deg: [-135, 0, -90]}
//   rgbd:                            # optional: the RGB-D sensor on the arm
//     link: arm_link
//     arm_from_sensor: {xyz: [1.0, 0.45, 0.7], rpy_deg: [-25, -17, -90]}
//     pinhole: {fx: 457, fy: 457, cx: 320, cy: 240, width: 640, height: 480}
//     rate_hz: 15
//     depth_range_m: [0.3, 10]
//     mesh: {step: 2, jump_abs_m: 0.05, jump_rel_per_px: 0.01, max_joint_skew_ms: 40, keep_ms: 1000}
//
// `machine` is optional: a rig without it (cameras on a car, a pole, a test stand) has no
// machine model; the renderer draws only the dome and every camera sees every dome vertex in
// its field of view. Such a rig cannot have an `rgbd` section (its sensor sits on a link).
//
// The camera frame is x right, y down, z forward; `upper_from_cam` places it in the upper frame
// (roll, pitch, yaw applied as R = Rz(yaw) Ry(pitch) Rx(roll), as URDF does).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "absl/status/statusor.h"
#include "calib/camera_model.h"
#include "scene/dome.h"
#include "scene/machine_model.h"
#include "scene/rgbd_sensor.h"

namespace excaview::scene {

struct RigCamera {
  std::string id;
  std::string model_kind;               // as in the file: ocam, opencv_fisheye, pinhole
  std::filesystem::path model_file;     // absolute after loading; empty for inline pinhole
  calib::CameraModel model;
  Eigen::Isometry3d upper_from_cam = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d cam_from_upper() const { return upper_from_cam.inverse(); }
};

struct BlendOptions {
  // Seed 000 Eq. 6: below this difference of incidence angles two cameras are cross-faded.
  double theta_th_rad = 10.0 * M_PI / 180.0;
};

struct Rig {
  std::filesystem::path path;
  MachineOptions machine;  // machine.urdf empty: the rig has no machine
  DomeOptions dome;
  BlendOptions blend;
  std::vector<RigCamera> cameras;
  // The depth sensor on the arm, if the rig has one (section `rgbd`, docs/RIG.md).
  std::optional<RgbdSensor> rgbd;

  bool has_machine() const { return !machine.urdf.empty(); }
  // Index of the camera with this id, or -1.
  int FindCamera(const std::string& id) const;
};

// Reads and validates a rig file: unknown keys, missing fields, duplicate camera ids, more than
// kMaxCameras cameras, unreadable model files, an RGB-D sensor that fails ValidateRgbdSensor are
// errors naming the file and line. (Whether the sensor's link exists is checked against the
// machine, when the depth pipeline is made.)
absl::StatusOr<Rig> ReadRig(const std::filesystem::path& path);
// Writes a rig file that ReadRig reads back (model files are referenced, not rewritten).
absl::Status WriteRig(const Rig& rig, const std::filesystem::path& path);

constexpr int kMaxCameras = 8;  // per-vertex camera masks are 8 bits

}  // namespace excaview::scene
