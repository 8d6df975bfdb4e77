#include "sim/simulator.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

#include "absl/strings/str_cat.h"
#include "scene/renderer.h"

namespace excaview::sim {
namespace {

struct KeyPose {
  double t, swing, boom, arm, bucket;
};

// Key poses of one cycle (radians). The ZX200's boom is raised at -1.137 and lowered at -0.1;
// the arm folds in towards 2.687; the bucket curls towards 2.372.
constexpr KeyPose kKeys[] = {
    {0.0, 0.0, -0.55, 1.35, 0.30},    // reach out over the pit
    {3.0, 0.0, -0.30, 1.70, 0.10},    // bucket down into the pit
    {6.5, 0.0, -0.35, 2.30, 1.20},    // drag and curl
    {8.5, 0.0, -0.85, 2.10, 1.90},    // lift
    {11.5, -1.45, -0.90, 1.80, 1.90}, // swing to the truck on the right
    {13.5, -1.45, -0.85, 1.30, -0.30},// dump
    {17.0, 0.0, -0.60, 1.40, 0.30},   // swing back
    {20.0, 0.0, -0.55, 1.35, 0.30},
};

}  // namespace

scene::JointAngles DiggingCycle::At(double t_s) {
  double t = std::fmod(t_s, kPeriodS);
  if (t < 0) t += kPeriodS;
  size_t k = 0;
  while (k + 2 < std::size(kKeys) && kKeys[k + 1].t <= t) ++k;
  const KeyPose& a = kKeys[k];
  const KeyPose& b = kKeys[k + 1];
  const double s = 0.5 - 0.5 * std::cos(M_PI * std::clamp((t - a.t) / (b.t - a.t), 0.0, 1.0));
  auto mix = [s](double x, double y) { return x + (y - x) * s; };
  return {{"swing_joint", mix(a.swing, b.swing)},
          {"boom_joint", mix(a.boom, b.boom)},
          {"arm_joint", mix(a.arm, b.arm)},
          {"bucket_joint", mix(a.bucket, b.bucket)}};
}

absl::StatusOr<std::unique_ptr<Simulator>> Simulator::Create(const scene::Rig& rig,
                                                             std::shared_ptr<scene::EmbreeDevice> device, SiteSpec site) {
  std::unique_ptr<Simulator> sim(new Simulator());
  sim->rig_ = rig;
  sim->device_ = std::move(device);
  auto machine = scene::MachineModel::Load(rig.machine);
  if (!machine.ok()) return machine.status();
  sim->machine_ = std::make_unique<scene::MachineModel>(std::move(*machine));
  sim->machine_scenes_ = std::make_unique<scene::MachineScenes>(sim->device_, *sim->machine_);
  sim->site_ = std::make_unique<Site>(sim->device_, std::move(site));
  // The arm is whatever moves relative to the upper structure when a joint other than the
  // swing moves: found by moving each such joint across its range, so no link names are needed.
  const scene::MachineModel& m = *sim->machine_;
  const scene::JointAngles neutral = m.NeutralPose();
  const std::vector<Eigen::Isometry3d> rest = m.UpperFromLinks(neutral);
  sim->arm_links_.assign(rest.size(), false);
  for (const scene::UrdfJoint& joint : m.actuated_joints()) {
    if (joint.name == m.swing_joint()) continue;
    scene::JointAngles moved = neutral;
    moved[joint.name] = joint.lower + 0.25 * (joint.upper - joint.lower);
    const std::vector<Eigen::Isometry3d> posed = m.UpperFromLinks(moved);
    for (size_t i = 0; i < rest.size(); ++i) {
      if (!posed[i].isApprox(rest[i], 1e-9)) sim->arm_links_[i] = true;
    }
  }
  if (auto s = sim->device_->TakeError(); !s.ok()) return s;
  return sim;
}

absl::StatusOr<Simulator::PosedScene> Simulator::Pose(const scene::JointAngles& angles,
                                                      MachineVisibility visibility) const {
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();
  PosedScene posed;
  posed.swing = valid->count(machine_->swing_joint()) ? valid->at(machine_->swing_joint()) : 0.0;
  const Eigen::Isometry3d base_from_upper = scene::MachineModel::BaseFromUpper(posed.swing);
  for (const Eigen::Isometry3d& t : machine_->UpperFromLinks(*valid)) posed.base_from_links.push_back(base_from_upper * t);
  std::vector<scene::EmbreeDevice::Instance> instances = {{site_->scene(), Eigen::Isometry3d::Identity()}};
  posed.instance_link = {-1};
  if (visibility != MachineVisibility::kInvisible) {
    const auto visual = scene::MachineScenes::Representation::kVisual;
    for (int link : machine_scenes_->InstanceLinks(visual, false)) {
      if (visibility == MachineVisibility::kArmInvisible && arm_links_[link]) continue;
      instances.push_back({machine_scenes_->links()[link].visual.get(), posed.base_from_links[link]});
      posed.instance_link.push_back(link);
    }
  }
  posed.scene = device_->MakeInstanceScene(instances);
  return posed;
}

Eigen::Vector3f Simulator::Trace(const PosedScene& posed, const Eigen::Vector3f& origin, const Eigen::Vector3f& dir,
                                 float spread_rad, float ortho_footprint_m, TruthLabel* label, Hit* hit) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh = scene::MakeRayHit(origin, dir);
  rtcIntersect1(posed.scene.get(), &context, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) {
    *label = TruthLabel::kNothing;
    if (hit) hit->distance = std::numeric_limits<float>::infinity();
    // A plain sky gradient: the dome shows it wherever cameras see above the walls.
    return Eigen::Vector3f(150.0f, 185.0f, 225.0f) * (0.8f + 0.2f * std::max(0.0f, dir.z()));
  }
  const Eigen::Vector3f p = origin + rh.ray.tfar * dir;
  Eigen::Vector3f n = Eigen::Vector3f(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z).normalized();
  const int link = posed.instance_link[rh.hit.instID[0]];
  if (link >= 0) n = (posed.base_from_links[link].linear().cast<float>() * n).normalized();
  if (n.dot(dir) > 0) n = -n;  // light the side the ray sees
  if (hit) *hit = {rh.ray.tfar, n};
  const float cos_incidence = std::max(std::abs(n.dot(dir)), 0.15f);
  const float footprint = (spread_rad > 0.0f ? rh.ray.tfar * spread_rad : ortho_footprint_m) / cos_incidence;
  if (link < 0) {
    if (rh.hit.geomID == static_cast<unsigned>(Material::kGround)) {
      const ClothSpec& c = site_->spec().cloth;
      const bool in_cloth = std::abs(p.x() - c.center.x()) <= 0.5 * (c.rows + 1) * c.square_m &&
                            std::abs(p.y() - c.center.y()) <= 0.5 * (c.cols + 1) * c.square_m;
      *label = p.z() < -1e-3f ? TruthLabel::kPit : in_cloth ? TruthLabel::kCloth : TruthLabel::kGround;
    } else {
      *label = TruthLabel::kObstacle;
    }
    return site_->Shade(rh.hit.geomID, rh.hit.primID, p, n, footprint);
  }
  *label = TruthLabel::kMachine;
  const Eigen::Vector3f albedo = machine_->links()[link].visual.AlbedoAt(rh.hit.primID, rh.hit.u, rh.hit.v);
  return (albedo * Site::Lighting(n)).cwiseMin(255.0f);
}

absl::StatusOr<cv::Mat> Simulator::RenderCamera(int camera, const scene::JointAngles& angles,
                                                MachineVisibility visibility) const {
  if (camera < 0 || camera >= static_cast<int>(rig_.cameras.size()))
    return absl::OutOfRangeError(absl::StrCat("no camera ", camera, " in the rig (", rig_.cameras.size(), " cameras)"));
  auto posed = Pose(angles, visibility);
  if (!posed.ok()) return posed.status();
  const scene::RigCamera& cam = rig_.cameras[camera];
  const Eigen::Isometry3d base_from_cam = scene::MachineModel::BaseFromUpper(posed->swing) * cam.upper_from_cam;
  const Eigen::Matrix3f rot = base_from_cam.linear().cast<float>();
  const Eigen::Vector3f origin = base_from_cam.translation().cast<float>();
  const int width = cam.model.width(), height = cam.model.height();
  const double max_incidence = cam.model.MaxIncidenceRad();
  cv::Mat image(height, width, CV_8UC3);
  cam.model.Visit([&](const auto& model) {
    tbb::parallel_for(tbb::blocked_range<int>(0, height, 8), [&](const tbb::blocked_range<int>& rows) {
      for (int y = rows.begin(); y != rows.end(); ++y) {
        std::uint8_t* out = image.ptr<std::uint8_t>(y);
        for (int x = 0; x < width; ++x) {
          const Eigen::Vector3d ray = model.CamFromImg(Eigen::Vector2d(x + 0.5, y + 0.5));
          Eigen::Vector3f color = Eigen::Vector3f::Zero();
          if (std::atan2(ray.head<2>().norm(), ray.z()) <= max_incidence) {
            const Eigen::Vector3d next = model.CamFromImg(Eigen::Vector2d(x + 1.5, y + 0.5));
            const float spread = static_cast<float>(std::acos(std::clamp(ray.dot(next), -1.0, 1.0)));
            TruthLabel label;
            color = Trace(*posed, origin, rot * ray.cast<float>(), std::max(spread, 1e-5f), 0.0f, &label);
          }
          scene::StoreRgb(color, out + 3 * x);
        }
      }
    });
  });
  return image;
}

namespace {

// A counter-based generator: one 64-bit mix per draw, so every pixel's noise is independent of
// the order in which threads render the pixels.
std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// A standard normal draw for `key` (Box-Muller on two 32-bit uniforms).
double GaussianFor(std::uint64_t key) {
  const std::uint64_t bits = SplitMix64(key);
  const double u1 = ((bits >> 32) + 0.5) / 4294967296.0;
  const double u2 = ((bits & 0xffffffffull) + 0.5) / 4294967296.0;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

}  // namespace

absl::StatusOr<scene::RgbdFrame> Simulator::RenderRgbd(const scene::RgbdSensor& sensor,
                                                       const scene::JointAngles& angles, const DepthNoiseModel& noise,
                                                       std::int64_t capture_us, cv::Mat* labels) const {
  if (auto s = scene::ValidateRgbdSensor(sensor); !s.ok()) return s;
  auto posed = Pose(angles, MachineVisibility::kVisible);
  if (!posed.ok()) return posed.status();
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();
  auto upper_from_sensor = scene::UpperFromSensor(*machine_, sensor, *valid);
  if (!upper_from_sensor.ok()) return upper_from_sensor.status();
  const Eigen::Isometry3d base_from_sensor = scene::MachineModel::BaseFromUpper(posed->swing) * *upper_from_sensor;
  const Eigen::Matrix3f rot = base_from_sensor.linear().cast<float>();
  const Eigen::Vector3f origin = base_from_sensor.translation().cast<float>();
  const Eigen::Vector3f axis = rot.col(2);
  const calib::PinholeModel& k = sensor.intrinsics;
  const float spread = static_cast<float>(1.0 / std::max(k.fx, k.fy));
  const double cos_max_incidence = std::cos(noise.max_incidence_deg * M_PI / 180.0);
  const std::uint64_t frame_key = SplitMix64(noise.seed ^ SplitMix64(static_cast<std::uint64_t>(capture_us)));

  scene::RgbdFrame frame;
  frame.capture_us = capture_us;
  frame.depth_mm.create(k.height, k.width, CV_16UC1);
  frame.rgb.create(k.height, k.width, CV_8UC3);
  if (labels) labels->create(k.height, k.width, CV_8U);
  tbb::parallel_for(tbb::blocked_range<int>(0, k.height, 8), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y != rows.end(); ++y) {
      std::uint16_t* depth_row = frame.depth_mm.ptr<std::uint16_t>(y);
      std::uint8_t* rgb_row = frame.rgb.ptr<std::uint8_t>(y);
      for (int x = 0; x < k.width; ++x) {
        const Eigen::Vector3f dir = rot * k.CamFromImg(Eigen::Vector2d(x + 0.5, y + 0.5)).cast<float>();
        TruthLabel label;
        Hit hit;
        const Eigen::Vector3f color = Trace(*posed, origin, dir, spread, 0.0f, &label, &hit);
        scene::StoreRgb(color, rgb_row + 3 * x);
        if (labels) labels->at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(label);
        // Depth is along the optical axis, not along the ray.
        const double z = static_cast<double>(hit.distance) * dir.dot(axis);
        std::uint16_t mm = 0;
        const bool steep = noise.incidence_dropout && -hit.normal_in_base.dot(dir) < cos_max_incidence;
        if (std::isfinite(z) && z <= noise.max_range_m && !steep) {
          double measured = z;
          if (noise.depth_noise) {
            const std::uint64_t key = frame_key ^ (static_cast<std::uint64_t>(y) << 32 | static_cast<std::uint32_t>(x));
            measured += noise.sigma_k_per_m * z * z * GaussianFor(key);
          }
          mm = static_cast<std::uint16_t>(std::clamp(std::lround(measured / scene::kDepthUnitM), 1l, 65535l));
        }
        depth_row[x] = mm;
      }
    }
  });
  return frame;
}

absl::StatusOr<std::vector<cv::Mat>> Simulator::RenderCameras(const scene::JointAngles& angles,
                                                              MachineVisibility visibility) const {
  std::vector<cv::Mat> images;
  for (size_t c = 0; c < rig_.cameras.size(); ++c) {
    auto image = RenderCamera(static_cast<int>(c), angles, visibility);
    if (!image.ok()) return image.status();
    images.push_back(std::move(*image));
  }
  return images;
}

absl::StatusOr<cv::Mat> Simulator::RenderTruth(const scene::VirtualCamera& view, const scene::JointAngles& angles,
                                               bool with_machine, cv::Mat* labels) const {
  if (auto s = view.Validate(); !s.ok()) return s;
  auto posed = Pose(angles, with_machine ? MachineVisibility::kVisible : MachineVisibility::kInvisible);
  if (!posed.ok()) return posed.status();
  const Eigen::Isometry3d base_from_view =
      view.frame == scene::ViewFrame::kBase ? view.parent_from_view
                                            : scene::MachineModel::BaseFromUpper(posed->swing) * view.parent_from_view;
  const Eigen::Matrix3f rot = base_from_view.linear().cast<float>();
  const Eigen::Vector3f trans = base_from_view.translation().cast<float>();
  const bool ortho = view.projection == scene::Projection::kOrthographic;
  const float spread = ortho ? 0.0f : static_cast<float>(1.0 / view.FocalPx());
  cv::Mat image(view.height, view.width, CV_8UC3);
  if (labels) labels->create(view.height, view.width, CV_8U);
  tbb::parallel_for(tbb::blocked_range<int>(0, view.height, 4), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y != rows.end(); ++y) {
      std::uint8_t* out = image.ptr<std::uint8_t>(y);
      for (int x = 0; x < view.width; ++x) {
        Eigen::Vector3d o, d;
        view.RayInView(x + 0.5, y + 0.5, &o, &d);
        TruthLabel label;
        const Eigen::Vector3f color = Trace(*posed, rot * o.cast<float>() + trans, rot * d.cast<float>(), spread,
                                            static_cast<float>(view.metres_per_pixel), &label);
        scene::StoreRgb(color, out + 3 * x);
        if (labels) labels->at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(label);
      }
    }
  });
  return image;
}

}  // namespace excaview::sim
