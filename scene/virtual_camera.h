// The operator's virtual camera: pinhole or orthographic, at any pose, up to 4096 x 4096.
//
// The view frame is the optical frame (x right, y down, z along the view). A view is placed
// either in `base` (fixed to the ground, e.g. `--pose`) or in `upper` (turning with the cab,
// which is how the presets behave: "rear" stays behind the cab when the machine swings).
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include "absl/status/statusor.h"

namespace excaview::scene {

enum class Projection { kPinhole, kOrthographic };
enum class ViewFrame { kBase, kUpper };

constexpr int kMaxViewSize = 4096;

struct VirtualCamera {
  Projection projection = Projection::kPinhole;
  ViewFrame frame = ViewFrame::kUpper;
  int width = 1280;
  int height = 720;
  double horizontal_fov_deg = 90.0;  // pinhole
  double metres_per_pixel = 0.01;    // orthographic
  Eigen::Isometry3d parent_from_view = Eigen::Isometry3d::Identity();

  // Rejects sizes outside 1..kMaxViewSize, fov outside (1, 170) degrees, scale <= 0.
  absl::Status Validate() const;

  // Focal length in pixels of the pinhole.
  double FocalPx() const;
  // Ray through continuous pixel (u, v), in the view frame (origin, unit direction).
  void RayInView(double u, double v, Eigen::Vector3d* origin, Eigen::Vector3d* direction) const;
};

// The optical frame of a camera at `eye` looking at `target`, with `up` (usually +z) up in the
// image: parent_from_view.
Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                         const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

// A pose given as x, y, z, roll, pitch, yaw (metres, radians) of a REP-103 body (x forward, y
// left, z up) whose forward axis is the view direction: the optical frame in the parent.
Eigen::Isometry3d OpticalFromBodyPose(const Eigen::Vector3d& xyz, const Eigen::Vector3d& rpy);

// Named views: birdseye (orthographic, top down over the swing axis, machine forward up in the
// image, `metres_per_pixel`), rear, left, right, front-high, operator (all in the upper frame).
absl::StatusOr<VirtualCamera> ViewPreset(std::string_view name, int width, int height,
                                         double metres_per_pixel = 0.01);
std::vector<std::string> ViewPresetNames();

}  // namespace excaview::scene
