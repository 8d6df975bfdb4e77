// The simulated machine's rig: four 185-degree OCam fisheyes on the ZX200's upper structure
// (front, rear, left, right), placed so that the arm hides a real part of the front views, and
// an RGB-D sensor on the arm looking down at the dig site in front of the bucket.
// The rig ships as assets/sim_rig/rig.yaml (2048 x 2048) and rig_512.yaml (512 x 512, same
// optics scaled, for fast tests); `excaview-sim write-rig` regenerates both from this code.
#pragma once

#include <filesystem>

#include "absl/status/statusor.h"
#include "scene/rig.h"

namespace excaview::sim {

struct SimCameraSpec {
  const char* id;
  Eigen::Vector3d eye;           // upper frame
  double yaw_deg;                // viewing direction about z (0 = forward)
  double pitch_down_deg;         // below the horizon
};

// The four cameras (upper frame).
const std::vector<SimCameraSpec>& SimCameraSpecs();

// The RGB-D sensor on the ZX200's arm (placement explained in sim_rig.cc): 640 x 480 at
// 15 Hz, 0.3-10 m, the default mesh options.
scene::RgbdSensor SimRgbdSensor();

// The rig in memory: cameras of `resolution` x `resolution` pixels (185 deg, image circle of
// 0.49 * resolution), the RGB-D sensor (the same at every resolution), the machine from
// `assets_dir`/zx200_description, the default dome.
scene::Rig MakeSimulatedRig(const std::filesystem::path& assets_dir, int resolution);

// Writes `rig_file` and the cameras' calib_results files into `dir`/cameras_<resolution>/.
absl::Status WriteSimulatedRig(const std::filesystem::path& assets_dir, int resolution,
                               const std::filesystem::path& rig_file);

// assets/ of this checkout (compiled in), or $EXCAVIEW_ASSETS when set: where the default
// machine and rig are found at run time.
std::filesystem::path DefaultAssetsDir();

}  // namespace excaview::sim
