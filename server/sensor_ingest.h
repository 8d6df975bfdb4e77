// The machine side of the daemon: validates each SensorFrame part by part, answers with an
// ack, and keeps the newest accepted data as an immutable snapshot for the pipeline.
#pragma once

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "excaview/v1/excaview.pb.h"
#include "scene/machine_model.h"
#include "scene/rig.h"

namespace excaview::server {

// The newest accepted sensor data. Never changed once published: the pipeline and any
// number of readers hold it through a shared_ptr.
struct SensorSnapshot {
  std::uint64_t version = 0;  // grows by one per accepted change
  struct Camera {
    std::shared_ptr<const std::string> jpeg;  // null: never received
    std::int64_t capture_unix_us = 0;
    std::int64_t received_unix_us = 0;
  };
  std::vector<Camera> cameras;  // rig order
  // The rig's RGB-D sensor: depth (width x height uint16 little-endian, mm) and the colour
  // JPEG registered to it (may be empty). Null depth: never received.
  struct Rgbd {
    std::shared_ptr<const std::string> depth_mm;
    std::shared_ptr<const std::string> colour_jpeg;
    std::int64_t capture_unix_us = 0;
    std::int64_t received_unix_us = 0;
  };
  Rgbd rgbd;
  bool has_joints = false;
  scene::JointAngles joints;    // validated, clamped into the limits
  std::int64_t joints_capture_unix_us = 0;
  std::uint64_t sensor_frame_sequence = 0;  // of the newest message that changed something
  std::int64_t received_unix_us = 0;        // when that message arrived
};

// Counters by reject reason (index = v1::RejectReason value).
using RejectionCounts = std::array<std::uint64_t, v1::RejectReason_ARRAYSIZE>;

class SensorIngest {
 public:
  SensorIngest(const scene::Rig& rig, const scene::MachineModel& machine, std::int64_t max_image_bytes);

  // Validates `frame` (its image bytes are moved out) and publishes the accepted parts.
  // Thread-safe. `now_unix_us` stands in for capture times left at 0.
  v1::SensorFrameAck Accept(v1::SensorFrame* frame, std::int64_t now_unix_us);

  // A new ingest stream: per-part timestamp order starts over (a replay that loops, a
  // machine that restarted with a new clock).
  void BeginStream();
  void SetConnected(bool connected);
  bool connected() const;

  std::shared_ptr<const SensorSnapshot> Latest() const;
  // Blocks until a snapshot newer than `seen_version` exists or `timeout` passes (then null).
  std::shared_ptr<const SensorSnapshot> WaitNewer(std::uint64_t seen_version, std::chrono::milliseconds timeout) const;
  // Wakes every waiter (shutdown).
  void WakeAll();

  // Counts a rejection found later, e.g. by the pipeline's decoder.
  void CountRejection(v1::RejectReason reason);
  RejectionCounts rejections() const;
  std::uint64_t frames_received() const;

 private:
  void Reject(v1::SensorFrameAck* ack, v1::SensorPart part, const std::string& id, v1::RejectReason reason,
              const std::string& message);

  const scene::Rig& rig_;
  const scene::MachineModel& machine_;
  const std::int64_t max_image_bytes_;

  mutable std::mutex mu_;
  mutable std::condition_variable changed_;
  std::shared_ptr<const SensorSnapshot> latest_;
  std::vector<std::int64_t> last_camera_capture_;  // this stream, per camera
  std::int64_t last_joints_capture_ = 0;
  std::int64_t last_rgbd_capture_ = 0;
  RejectionCounts rejections_{};
  std::uint64_t frames_received_ = 0;
  bool connected_ = false;
};

}  // namespace excaview::server
