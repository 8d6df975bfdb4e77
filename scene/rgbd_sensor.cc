#include "scene/rgbd_sensor.h"

#include <cmath>
#include <limits>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "scene/image_io.h"

namespace excaview::scene {

absl::Status ValidateRgbdSensor(const RgbdSensor& sensor) {
  const calib::PinholeModel& k = sensor.intrinsics;
  if (!(k.fx > 0 && k.fy > 0 && std::isfinite(k.fx) && std::isfinite(k.fy) && std::isfinite(k.cx) &&
        std::isfinite(k.cy) && k.width > 0 && k.height > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id,
                                                   "': intrinsics need finite, positive fx, fy, width, height"));
  }
  constexpr double kMaxDepthM = std::numeric_limits<std::uint16_t>::max() * kDepthUnitM;
  if (!(sensor.min_depth_m > 0.0 && sensor.min_depth_m < sensor.max_depth_m && sensor.max_depth_m <= kMaxDepthM)) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id, "': depth range [", sensor.min_depth_m,
                                                   ", ", sensor.max_depth_m, "] m must satisfy 0 < min < max <= ",
                                                   kMaxDepthM));
  }
  if (!(sensor.rate_hz > 0.0 && sensor.rate_hz <= 1000.0)) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id, "': rate_hz must be in (0, 1000]"));
  }
  const DepthMeshOptions& m = sensor.mesh;
  if (m.step < 1 || m.step > 64 || m.step >= k.width || m.step >= k.height) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id, "': mesh step ", m.step,
                                                   " must be in 1..64 and smaller than the image"));
  }
  if (!(m.jump_abs_m >= 0.0 && m.jump_rel_per_px >= 0.0 && std::isfinite(m.jump_abs_m) &&
        std::isfinite(m.jump_rel_per_px))) {
    return absl::InvalidArgumentError(
        absl::StrCat("RGB-D sensor '", sensor.id, "': jump_abs_m and jump_rel_per_px must be finite and >= 0"));
  }
  if (!(m.max_joint_skew_s >= 0.0 && m.keep_s >= 0.0 && std::isfinite(m.max_joint_skew_s) && std::isfinite(m.keep_s))) {
    return absl::InvalidArgumentError(
        absl::StrCat("RGB-D sensor '", sensor.id, "': max_joint_skew and keep times must be finite and >= 0"));
  }
  return absl::OkStatus();
}

absl::Status ValidateRgbdFrame(const RgbdSensor& sensor, const RgbdFrame& frame) {
  const int w = sensor.intrinsics.width, h = sensor.intrinsics.height;
  if (frame.depth_mm.empty() || frame.depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id,
                                                   "': depth must be a non-empty 16-bit single-channel image (mm)"));
  }
  if (frame.depth_mm.cols != w || frame.depth_mm.rows != h) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id, "': depth frame is ",
                                                   frame.depth_mm.cols, "x", frame.depth_mm.rows,
                                                   " but the intrinsics are for ", w, "x", h));
  }
  if (frame.rgb.empty() || frame.rgb.type() != CV_8UC3) {
    return absl::InvalidArgumentError(
        absl::StrCat("RGB-D sensor '", sensor.id, "': colour must be a non-empty 8-bit RGB image"));
  }
  if (frame.rgb.cols != w || frame.rgb.rows != h) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor.id, "': colour frame is ", frame.rgb.cols,
                                                   "x", frame.rgb.rows, " but it must be registered to the ", w, "x",
                                                   h, " depth image"));
  }
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Isometry3d> UpperFromSensor(const MachineModel& machine, const RgbdSensor& sensor,
                                                  const JointAngles& angles) {
  const int link = machine.LinkIndex(sensor.link);
  if (link < 0) {
    return absl::NotFoundError(absl::StrCat("RGB-D sensor '", sensor.id, "' is fixed to link '", sensor.link,
                                            "', which the machine '", machine.robot_name(), "' does not have"));
  }
  // Forward kinematics of every link is a handful of 4x4 products; not worth a chain-only path.
  return machine.UpperFromLinks(angles)[link] * sensor.link_from_sensor;
}

absl::StatusOr<RgbdFrame> ReadRgbdFiles(const RgbdSensor& sensor, const std::filesystem::path& depth_path,
                                        const std::filesystem::path& colour_path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(depth_path, ec)) {
    return absl::NotFoundError(absl::StrCat(depth_path.string(), ": no such depth image"));
  }
  RgbdFrame frame;
  frame.depth_mm = cv::imread(depth_path.string(), cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
  if (frame.depth_mm.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(depth_path.string(), ": not an image OpenCV can read"));
  }
  if (frame.depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat(depth_path.string(),
                                                   ": a depth image must be single-channel 16-bit (millimetres); "
                                                   "this one has ", frame.depth_mm.elemSize1() * 8, "-bit samples"));
  }
  if (colour_path.empty()) {
    frame.rgb = cv::Mat(frame.depth_mm.rows, frame.depth_mm.cols, CV_8UC3, cv::Scalar(128, 128, 128));
  } else {
    auto rgb = ReadImage(colour_path);
    if (!rgb.ok()) return rgb.status();
    frame.rgb = *std::move(rgb);
  }
  if (auto s = ValidateRgbdFrame(sensor, frame); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(depth_path.string(), ": ", s.message()));
  }
  return frame;
}

}  // namespace excaview::scene
