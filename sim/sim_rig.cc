#include "sim/sim_rig.h"

#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "calib/calib_io.h"
#include "calib/rigid.h"
#include "scene/virtual_camera.h"

namespace excaview::sim {

const std::vector<SimCameraSpec>& SimCameraSpecs() {
  // Mounted 10+ cm clear of the body's surfaces, looking outward and down.
  static const std::vector<SimCameraSpec> specs = {
      {"front", {1.95, 0.75, 2.55}, 0.0, 40.0},
      {"rear", {-3.05, 0.0, 2.70}, 180.0, 40.0},
      {"left", {-0.50, 1.60, 3.45}, 90.0, 45.0},
      {"right", {-0.50, -1.60, 3.45}, -90.0, 45.0},
  };
  return specs;
}

scene::RgbdSensor SimRgbdSensor() {
  scene::RgbdSensor sensor;
  sensor.id = "arm";
  sensor.link = "arm_link";
  // On the left side of the stick (arm_link y = +0.45, clear of its 0.26 m half width), a third
  // of the way down, looking along the stick towards the bucket, tilted forward and out: while
  // digging it sees the pit from about 3 m, with the bucket in the lower right of the image.
  // (About LookAt from (1.0, 0.45, 0.7) along (0.5, 0.3, 1.0), image up = -x, rounded.)
  sensor.link_from_sensor = calib::IsometryFromXyzRpy(Eigen::Vector3d(1.0, 0.45, 0.7),
                                                      Eigen::Vector3d(-25.0, -17.0, -90.0) * (M_PI / 180.0));
  sensor.intrinsics = {457.0, 457.0, 320.0, 240.0, 640, 480};
  sensor.rate_hz = 15.0;
  sensor.min_depth_m = 0.3;
  sensor.max_depth_m = 10.0;
  return sensor;
}

scene::Rig MakeSimulatedRig(const std::filesystem::path& assets_dir, int resolution) {
  scene::Rig rig;
  rig.machine.urdf = assets_dir / "zx200_description/urdf/zx200.urdf";
  rig.machine.package_dirs = {assets_dir};
  for (const SimCameraSpec& spec : SimCameraSpecs()) {
    scene::RigCamera cam;
    cam.id = spec.id;
    cam.model_kind = "ocam";
    cam.model = calib::MakeEquidistantOCam(resolution, resolution, 185.0, 0.49 * resolution);
    const double yaw = spec.yaw_deg * M_PI / 180.0;
    const double pitch = spec.pitch_down_deg * M_PI / 180.0;
    const Eigen::Vector3d dir(std::cos(pitch) * std::cos(yaw), std::cos(pitch) * std::sin(yaw), -std::sin(pitch));
    cam.upper_from_cam = scene::LookAt(spec.eye, spec.eye + dir);
    rig.cameras.push_back(std::move(cam));
  }
  rig.rgbd = SimRgbdSensor();
  return rig;
}

absl::Status WriteSimulatedRig(const std::filesystem::path& assets_dir, int resolution,
                               const std::filesystem::path& rig_file) {
  scene::Rig rig = MakeSimulatedRig(assets_dir, resolution);
  const std::filesystem::path dir = std::filesystem::absolute(rig_file).parent_path();
  const std::filesystem::path cam_dir = dir / absl::StrCat("cameras_", resolution);
  std::error_code ec;
  std::filesystem::create_directories(cam_dir, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat("cannot create ", cam_dir.string(), ": ", ec.message()));
  for (scene::RigCamera& cam : rig.cameras) {
    cam.model_file = cam_dir / (cam.id + ".txt");
    const auto& ocam = std::get<calib::OCamModel>(cam.model.variant());
    if (auto s = calib::WriteOCamCalib(ocam, cam.model_file); !s.ok()) return s;
  }
  return scene::WriteRig(rig, rig_file);
}

std::filesystem::path DefaultAssetsDir() {
  if (const char* env = std::getenv("EXCAVIEW_ASSETS"); env != nullptr && *env != '\0') return env;
  return EXCAVIEW_DEFAULT_ASSETS_DIR;
}

}  // namespace excaview::sim
