#include "scene/rgbd_updater.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace excaview::scene {

absl::StatusOr<std::unique_ptr<DepthMeshUpdater>> DepthMeshUpdater::Create(std::shared_ptr<EmbreeDevice> device,
                                                                            const MachineModel& machine,
                                                                            const RgbdSensor& sensor,
                                                                            DepthBvhUpdate bvh) {
  auto builder = DepthMeshBuilder::Create(sensor);
  if (!builder.ok()) return builder.status();
  if (machine.LinkIndex(sensor.link) < 0) {
    return absl::NotFoundError(absl::StrCat("RGB-D sensor '", sensor.id, "' is fixed to link '", sensor.link,
                                            "', which the machine '", machine.robot_name(), "' does not have"));
  }
  std::unique_ptr<DepthMeshUpdater> updater(new DepthMeshUpdater(std::move(*builder)));
  updater->device_ = std::move(device);
  updater->machine_ = &machine;
  updater->bvh_ = bvh;
  return updater;
}

absl::StatusOr<std::shared_ptr<DepthMeshFrame>> DepthMeshUpdater::FreeSlot() {
  // use_count() == 1: only the pool holds it, so no reader can be tracing it, and no reader can
  // get a new reference either (they only ever copy from one they already hold).
  for (const std::shared_ptr<DepthMeshFrame>& slot : pool_) {
    if (slot.use_count() == 1) return slot;
  }
  if (pool_.size() >= kMaxPool) {
    return absl::ResourceExhaustedError(absl::StrCat("all ", kMaxPool,
                                                     " depth meshes are still held by readers; frame skipped"));
  }
  auto slot = std::make_shared<DepthMeshFrame>();
  if (bvh_ == DepthBvhUpdate::kNone) {
    pool_.push_back(slot);
    return slot;
  }
  const size_t vertices = static_cast<size_t>(builder_.cols()) * builder_.rows();
  const size_t triangles = 2u * (builder_.cols() - 1) * (builder_.rows() - 1);
  auto geometry = DepthMeshGeometry::Create(device_, vertices, triangles, bvh_);
  if (!geometry.ok()) return geometry.status();
  slot->geometry = std::move(*geometry);
  pool_.push_back(slot);
  return slot;
}

absl::Status DepthMeshUpdater::Update(const RgbdFrame& frame, const JointAngles& angles, std::int64_t angles_us) {
  const RgbdSensor& sensor = builder_.sensor();
  if (auto s = ValidateRgbdFrame(sensor, frame); !s.ok()) return s;
  const double skew_s = std::abs(static_cast<double>(frame.capture_us - angles_us)) * 1e-6;
  if (skew_s > sensor.mesh.max_joint_skew_s) {
    return absl::FailedPreconditionError(absl::StrCat(
        "RGB-D sensor '", sensor.id, "': depth frame at ", frame.capture_us, " us and joint angles at ", angles_us,
        " us are ", skew_s * 1e3, " ms apart, more than max_joint_skew_ms ", sensor.mesh.max_joint_skew_s * 1e3,
        ": the sensor pose would be wrong"));
  }
  if (current_ != nullptr && frame.capture_us <= current_->mesh.capture_us) {
    return absl::FailedPreconditionError(absl::StrCat("RGB-D sensor '", sensor.id, "': depth frame at ",
                                                      frame.capture_us, " us is not newer than the current mesh (",
                                                      current_->mesh.capture_us, " us)"));
  }
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();
  auto upper_from_sensor = UpperFromSensor(*machine_, sensor, *valid);
  if (!upper_from_sensor.ok()) return upper_from_sensor.status();
  const auto swing = valid->find(machine_->swing_joint());
  const Eigen::Isometry3d base_from_upper = MachineModel::BaseFromUpper(swing == valid->end() ? 0.0 : swing->second);

  auto slot = FreeSlot();
  if (!slot.ok()) return slot.status();
  DepthMeshFrame& target = **slot;
  if (auto s = builder_.Build(frame, *upper_from_sensor, base_from_upper, &target.mesh); !s.ok()) return s;
  if (target.geometry) {
    if (auto s = target.geometry->Update(target.mesh); !s.ok()) return s;
  }
  current_ = *slot;
  return absl::OkStatus();
}

std::shared_ptr<const DepthMeshFrame> DepthMeshUpdater::Current(std::int64_t now_us) {
  if (current_ != nullptr &&
      static_cast<double>(now_us - current_->mesh.capture_us) * 1e-6 > builder_.sensor().mesh.keep_s) {
    current_.reset();
  }
  return current_;
}

}  // namespace excaview::scene
