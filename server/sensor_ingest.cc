#include "server/sensor_ingest.h"

#include <cmath>
#include <set>

#include "absl/strings/str_cat.h"
#include "scene/image_io.h"

namespace excaview::server {

SensorIngest::SensorIngest(const scene::Rig& rig, const scene::MachineModel& machine, std::int64_t max_image_bytes)
    : rig_(rig), machine_(machine), max_image_bytes_(max_image_bytes) {
  auto first = std::make_shared<SensorSnapshot>();
  first->cameras.resize(rig.cameras.size());
  latest_ = std::move(first);
  last_camera_capture_.assign(rig.cameras.size(), 0);
}

void SensorIngest::Reject(v1::SensorFrameAck* ack, v1::SensorPart part, const std::string& id,
                          v1::RejectReason reason, const std::string& message) {
  v1::PartRejection* r = ack->add_rejections();
  r->set_part(part);
  r->set_id(id);
  r->set_reason(reason);
  r->set_message(message);
  ++rejections_[reason];
}

v1::SensorFrameAck SensorIngest::Accept(v1::SensorFrame* frame, std::int64_t now_unix_us) {
  v1::SensorFrameAck ack;
  ack.set_sequence(frame->sequence());
  ack.set_received_unix_us(now_unix_us);
  // The JPEG header check needs no lock; a codec per thread keeps it cheap.
  thread_local scene::JpegCodec codec;

  std::lock_guard<std::mutex> lock(mu_);
  ++frames_received_;
  auto next = std::make_shared<SensorSnapshot>(*latest_);
  int parts = 0, accepted = 0;

  std::set<int> seen;
  for (v1::CameraImage& image : *frame->mutable_images()) {
    ++parts;
    const std::string& id = image.camera_id();
    const int c = rig_.FindCamera(id);
    if (c < 0) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_UNKNOWN_CAMERA,
             absl::StrCat("camera '", id, "' is not in the rig"));
      continue;
    }
    if (!seen.insert(c).second) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_DUPLICATE_PART,
             absl::StrCat("camera '", id, "' appears twice in one frame"));
      continue;
    }
    if (static_cast<std::int64_t>(image.jpeg().size()) > max_image_bytes_) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_OVERSIZE,
             absl::StrCat(id, ": JPEG of ", image.jpeg().size(), " bytes, the limit is ", max_image_bytes_));
      continue;
    }
    auto size = codec.ReadSize(reinterpret_cast<const std::uint8_t*>(image.jpeg().data()), image.jpeg().size());
    if (!size.ok()) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_UNDECODABLE_IMAGE,
             absl::StrCat(id, ": ", size.status().message()));
      continue;
    }
    const calib::CameraModel& model = rig_.cameras[c].model;
    if (size->first != model.width() || size->second != model.height()) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_SIZE_MISMATCH,
             absl::StrCat(id, ": ", size->first, "x", size->second, " JPEG, the calibration is ", model.width(), "x",
                          model.height()));
      continue;
    }
    const std::int64_t capture = image.capture_unix_us() != 0 ? image.capture_unix_us() : now_unix_us;
    if (capture <= last_camera_capture_[c]) {
      Reject(&ack, v1::SENSOR_PART_CAMERA_IMAGE, id, v1::REJECT_REASON_TIMESTAMP_BACKWARDS,
             absl::StrCat(id, ": capture time ", capture, " us is not after the last accepted ", last_camera_capture_[c]));
      continue;
    }
    last_camera_capture_[c] = capture;
    SensorSnapshot::Camera& slot = next->cameras[c];
    slot.jpeg = std::make_shared<const std::string>(std::move(*image.mutable_jpeg()));
    slot.capture_unix_us = capture;
    slot.received_unix_us = now_unix_us;
    ++accepted;
  }

  if (frame->has_joints()) {
    ++parts;
    const v1::JointState& js = frame->joints();
    scene::JointAngles angles;
    bool ok = true;
    auto known = [&](const std::string& name) {
      for (const auto* list : {&machine_.actuated_joints(), &machine_.passive_joints()})
        for (const scene::UrdfJoint& j : *list)
          if (j.name == name) return true;
      return false;
    };
    for (const auto& [name, value] : js.positions()) {
      if (!known(name)) {
        Reject(&ack, v1::SENSOR_PART_JOINTS, name, v1::REJECT_REASON_UNKNOWN_JOINT,
               absl::StrCat("joint '", name, "' is not a moving joint of ", machine_.robot_name()));
        ok = false;
      } else if (!std::isfinite(value)) {
        Reject(&ack, v1::SENSOR_PART_JOINTS, name, v1::REJECT_REASON_JOINT_NOT_FINITE,
               absl::StrCat("joint '", name, "' is ", value));
        ok = false;
      }
      angles[name] = value;
    }
    if (ok) {
      for (const scene::UrdfJoint& j : machine_.actuated_joints()) {
        if (!angles.count(j.name)) {
          Reject(&ack, v1::SENSOR_PART_JOINTS, j.name, v1::REJECT_REASON_MISSING_JOINT,
                 absl::StrCat("joint '", j.name, "' is required"));
          ok = false;
        }
      }
    }
    absl::StatusOr<scene::JointAngles> valid;
    if (ok) {
      valid = machine_.Validate(angles);
      if (!valid.ok()) {
        // Names, finiteness and presence were checked above: what is left is a limit.
        Reject(&ack, v1::SENSOR_PART_JOINTS, "", v1::REJECT_REASON_JOINT_OUT_OF_LIMITS,
               std::string(valid.status().message()));
        ok = false;
      }
    }
    const std::int64_t capture = js.capture_unix_us() != 0 ? js.capture_unix_us() : now_unix_us;
    if (ok && capture <= last_joints_capture_) {
      Reject(&ack, v1::SENSOR_PART_JOINTS, "", v1::REJECT_REASON_TIMESTAMP_BACKWARDS,
             absl::StrCat("joints: capture time ", capture, " us is not after the last accepted ", last_joints_capture_));
      ok = false;
    }
    if (ok) {
      last_joints_capture_ = capture;
      next->has_joints = true;
      next->joints = *std::move(valid);
      next->joints_capture_unix_us = capture;
      ++accepted;
    }
  }

  bool rgbd_seen = false;
  for (v1::RgbdImage& rgbd : *frame->mutable_rgbd()) {
    ++parts;
    const std::string id = rgbd.sensor_id().empty() && rig_.rgbd ? rig_.rgbd->id : rgbd.sensor_id();
    if (!rig_.rgbd || id != rig_.rgbd->id) {
      Reject(&ack, v1::SENSOR_PART_RGBD, rgbd.sensor_id(), v1::REJECT_REASON_UNKNOWN_SENSOR,
             rig_.rgbd ? absl::StrCat("RGB-D sensor '", rgbd.sensor_id(), "' is not in the rig (it has '", rig_.rgbd->id, "')")
                       : std::string("the rig has no RGB-D sensor"));
      continue;
    }
    if (rgbd_seen) {
      Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_DUPLICATE_PART, absl::StrCat(id, ": twice in one frame"));
      continue;
    }
    rgbd_seen = true;
    const int w = rig_.rgbd->intrinsics.width, h = rig_.rgbd->intrinsics.height;
    if (rgbd.width() != w || rgbd.height() != h ||
        rgbd.depth_mm().size() != static_cast<size_t>(w) * static_cast<size_t>(h) * 2) {
      Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_SIZE_MISMATCH,
             absl::StrCat(id, ": depth ", rgbd.width(), "x", rgbd.height(), " with ", rgbd.depth_mm().size(),
                          " bytes, the rig expects ", w, "x", h, " (", 2 * w * h, " bytes)"));
      continue;
    }
    if (static_cast<std::int64_t>(rgbd.colour_jpeg().size()) > max_image_bytes_) {
      Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_OVERSIZE,
             absl::StrCat(id, ": colour JPEG of ", rgbd.colour_jpeg().size(), " bytes, the limit is ", max_image_bytes_));
      continue;
    }
    if (!rgbd.colour_jpeg().empty()) {
      auto size = codec.ReadSize(reinterpret_cast<const std::uint8_t*>(rgbd.colour_jpeg().data()), rgbd.colour_jpeg().size());
      if (!size.ok()) {
        Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_UNDECODABLE_IMAGE,
               absl::StrCat(id, ": colour: ", size.status().message()));
        continue;
      }
      if (size->first != w || size->second != h) {
        Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_SIZE_MISMATCH,
               absl::StrCat(id, ": colour JPEG ", size->first, "x", size->second, ", the depth is ", w, "x", h));
        continue;
      }
    }
    const std::int64_t capture = rgbd.capture_unix_us() != 0 ? rgbd.capture_unix_us() : now_unix_us;
    if (capture <= last_rgbd_capture_) {
      Reject(&ack, v1::SENSOR_PART_RGBD, id, v1::REJECT_REASON_TIMESTAMP_BACKWARDS,
             absl::StrCat(id, ": capture time ", capture, " us is not after the last accepted ", last_rgbd_capture_));
      continue;
    }
    last_rgbd_capture_ = capture;
    next->rgbd.depth_mm = std::make_shared<const std::string>(std::move(*rgbd.mutable_depth_mm()));
    next->rgbd.colour_jpeg = std::make_shared<const std::string>(std::move(*rgbd.mutable_colour_jpeg()));
    next->rgbd.capture_unix_us = capture;
    next->rgbd.received_unix_us = now_unix_us;
    ++accepted;
  }

  if (parts == 0 || accepted == parts) {
    ack.set_result(v1::ACK_RESULT_ACCEPTED);
  } else {
    ack.set_result(accepted == 0 ? v1::ACK_RESULT_REJECTED : v1::ACK_RESULT_PARTIALLY_ACCEPTED);
  }
  if (accepted > 0) {
    next->version = latest_->version + 1;
    next->sensor_frame_sequence = frame->sequence();
    next->received_unix_us = now_unix_us;
    latest_ = std::move(next);
    changed_.notify_all();
  }
  return ack;
}

void SensorIngest::BeginStream() {
  std::lock_guard<std::mutex> lock(mu_);
  last_camera_capture_.assign(rig_.cameras.size(), 0);
  last_joints_capture_ = 0;
  last_rgbd_capture_ = 0;
}

void SensorIngest::SetConnected(bool connected) {
  std::lock_guard<std::mutex> lock(mu_);
  connected_ = connected;
}

bool SensorIngest::connected() const {
  std::lock_guard<std::mutex> lock(mu_);
  return connected_;
}

std::shared_ptr<const SensorSnapshot> SensorIngest::Latest() const {
  std::lock_guard<std::mutex> lock(mu_);
  return latest_;
}

std::shared_ptr<const SensorSnapshot> SensorIngest::WaitNewer(std::uint64_t seen_version,
                                                              std::chrono::milliseconds timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  if (!changed_.wait_for(lock, timeout, [&] { return latest_->version > seen_version; })) return nullptr;
  return latest_;
}

void SensorIngest::WakeAll() { changed_.notify_all(); }

void SensorIngest::CountRejection(v1::RejectReason reason) {
  std::lock_guard<std::mutex> lock(mu_);
  ++rejections_[reason];
}

RejectionCounts SensorIngest::rejections() const {
  std::lock_guard<std::mutex> lock(mu_);
  return rejections_;
}

std::uint64_t SensorIngest::frames_received() const {
  std::lock_guard<std::mutex> lock(mu_);
  return frames_received_;
}

}  // namespace excaview::server
