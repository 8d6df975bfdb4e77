// The ground-truth simulator: the dig site and the machine rendered with Embree from their
// true geometry, seen by the rig's fisheye cameras or by any virtual camera.
//
// It shares the camera models and the machine model with the renderer (they are the truth
// here), but never the dome: ground-truth views trace the real site, so errors of the dome
// approximation and of arm removal show up instead of cancelling out.
#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "scene/machine_model.h"
#include "scene/machine_scene.h"
#include "scene/rgbd_sensor.h"
#include "scene/rig.h"
#include "scene/virtual_camera.h"
#include "sim/site.h"

namespace excaview::sim {

// What a truth pixel shows, for the fidelity tests.
enum class TruthLabel : std::uint8_t {
  kNothing = 0,
  kGround = 1,    // flat ground (z = 0) outside the pit and the cloth
  kCloth = 2,
  kPit = 3,       // ground below z = 0
  kObstacle = 4,  // truck, person, walls, pipe
  kMachine = 5,   // any link of the machine
};

// What of the machine the simulated cameras see.
enum class MachineVisibility {
  kVisible,
  kInvisible,     // the whole machine: what unobstructed cameras would see
  kArmInvisible,  // only the links the arm joints move (boom, arm, bucket) are invisible
};

// A digging cycle: reach out, dig in the pit, curl, lift, swing to the truck, dump, swing back.
// Smooth (cosine-eased) between key poses; periodic with period kPeriodS.
struct DiggingCycle {
  static constexpr double kPeriodS = 20.0;
  static scene::JointAngles At(double t_s);
};

// How the simulated RGB-D sensor errs. Deterministic: the noise of a pixel depends only on
// `seed`, the frame's capture time and the pixel, so a frame renders the same on any thread
// count and every run.
struct DepthNoiseModel {
  // Gaussian depth noise with sigma = sigma_k_per_m * z^2 (z the true depth in metres): the
  // quadratic growth of triangulating (structured light, stereo) sensors; 0.0015 gives 1.4 cm
  // at 3 m and 15 cm at 10 m.
  bool depth_noise = true;
  double sigma_k_per_m = 0.0015;
  // No return where the ray meets the surface more obliquely than this (angle between the ray
  // and the surface normal): too little light comes back.
  bool incidence_dropout = true;
  double max_incidence_deg = 80.0;
  // No return farther than this (depth along the optical axis), noise or not.
  double max_range_m = 10.0;
  std::uint64_t seed = 1;

  // True depths (only quantised to millimetres and cut at max_range_m): no noise, no dropouts.
  static DepthNoiseModel Exact() {
    DepthNoiseModel m;
    m.depth_noise = false;
    m.incidence_dropout = false;
    return m;
  }
};

class Simulator {
 public:
  static absl::StatusOr<std::unique_ptr<Simulator>> Create(const scene::Rig& rig,
                                                           std::shared_ptr<scene::EmbreeDevice> device,
                                                           SiteSpec site = SiteSpec::Default());

  // The fisheye image of rig camera `camera` (RGB8, at its calibration's resolution) with the
  // machine at `angles`. With `machine_visible` false the machine is invisible to the camera:
  // what an unobstructed camera would see, the reference for arm removal.
  absl::StatusOr<cv::Mat> RenderCamera(int camera, const scene::JointAngles& angles,
                                       MachineVisibility visibility = MachineVisibility::kVisible) const;
  absl::StatusOr<std::vector<cv::Mat>> RenderCameras(
      const scene::JointAngles& angles, MachineVisibility visibility = MachineVisibility::kVisible) const;

  // Links moved relative to the upper structure by a joint other than the swing: the arm.
  const std::vector<bool>& arm_links() const { return arm_links_; }

  // The true view of the site from a virtual camera, with or without the machine. `labels`
  // (optional) receives a CV_8U TruthLabel per pixel.
  absl::StatusOr<cv::Mat> RenderTruth(const scene::VirtualCamera& view, const scene::JointAngles& angles,
                                      bool with_machine, cv::Mat* labels = nullptr) const;

  // One frame of the RGB-D sensor at its pose from forward kinematics (`angles`), machine
  // visible (the sensor sees the bucket), depth in millimetres along the optical axis with the
  // noise model applied, colour as the fisheye cameras see the same surfaces. `labels`
  // (optional) receives a CV_8U TruthLabel per pixel. Errors: the sensor fails
  // ValidateRgbdSensor, its link is not in the machine, the angles fail Validate.
  absl::StatusOr<scene::RgbdFrame> RenderRgbd(const scene::RgbdSensor& sensor, const scene::JointAngles& angles,
                                              const DepthNoiseModel& noise, std::int64_t capture_us = 0,
                                              cv::Mat* labels = nullptr) const;

  const Site& site() const { return *site_; }
  const scene::MachineModel& machine() const { return *machine_; }
  const scene::Rig& rig() const { return rig_; }

 private:
  Simulator() = default;
  struct PosedScene {
    scene::ScenePtr scene;          // instance 0: site, then machine links
    std::vector<int> instance_link; // -1 for the site
    std::vector<Eigen::Isometry3d> base_from_links;
    double swing = 0.0;
  };
  absl::StatusOr<PosedScene> Pose(const scene::JointAngles& angles, MachineVisibility visibility) const;
  struct Hit {
    float distance = 0.0f;  // along the ray; infinite for a miss
    Eigen::Vector3f normal_in_base = Eigen::Vector3f::Zero();  // unit, facing the ray
  };
  // Traces one ray (base frame); returns colour and label, and the hit if `hit` is given.
  // `spread_rad` is the angle one pixel subtends (0 for orthographic rays, which use
  // `ortho_footprint_m`).
  Eigen::Vector3f Trace(const PosedScene& posed, const Eigen::Vector3f& origin, const Eigen::Vector3f& dir,
                        float spread_rad, float ortho_footprint_m, TruthLabel* label, Hit* hit = nullptr) const;

  scene::Rig rig_;
  std::shared_ptr<scene::EmbreeDevice> device_;
  std::unique_ptr<scene::MachineModel> machine_;
  std::unique_ptr<scene::MachineScenes> machine_scenes_;
  std::unique_ptr<Site> site_;
  std::vector<bool> arm_links_;
};

}  // namespace excaview::sim
