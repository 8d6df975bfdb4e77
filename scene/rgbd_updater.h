// Per-machine RGB-D state: turns each depth frame into a published, immutable depth mesh (with
// its Embree scene unless the updater was made with DepthBvhUpdate::kNone), and decides how
// long a mesh stays on screen when frames go bad.
//
// The rule for the last good mesh:
//   - a frame that builds becomes the current mesh;
//   - a frame that fails (wrong size or type, no returns, no triangle, joint angles too far
//     from its capture time, joint angles the machine rejects, older than the current mesh)
//     changes nothing: Update returns the error and the last good mesh stays current;
//   - Current(now) returns the last good mesh while now - capture <= keep_s and drops it for
//     good after that (a stalled or blinded sensor must not leave a stale pit on screen).
// The machine's clock (the clock of capture and joint times) is the only clock here: callers
// pass `now_us`, so the rule is testable and replayable.
//
// Published meshes are shared with readers (renderers drawing them while the next frame is
// built). Update never touches a published mesh a reader still holds: it builds into a pooled
// one nobody else references, so in steady state (readers let go within a frame or two) it
// allocates nothing. The updater itself is not thread-safe: one pipeline thread calls Update and
// Current and hands the shared meshes on to readers.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "scene/depth_mesh.h"
#include "scene/machine_model.h"
#include "scene/rgbd_sensor.h"

namespace excaview::scene {

// One published depth frame: the mesh and the Embree scene built from it (none when the
// updater was made with DepthBvhUpdate::kNone).
struct DepthMeshFrame {
  DepthMesh mesh;
  std::unique_ptr<DepthMeshGeometry> geometry;
  bool traceable() const { return geometry != nullptr; }
  RTCScene scene() const { return geometry->scene(); }  // only when traceable()
};

class DepthMeshUpdater {
 public:
  // `machine` must outlive the updater. Errors: the sensor fails ValidateRgbdSensor, or its
  // link is not in the machine.
  static absl::StatusOr<std::unique_ptr<DepthMeshUpdater>> Create(std::shared_ptr<EmbreeDevice> device,
                                                                  const MachineModel& machine,
                                                                  const RgbdSensor& sensor,
                                                                  DepthBvhUpdate bvh = kDefaultDepthBvhUpdate);

  // Builds a mesh from `frame` posed by `angles` (sampled at `angles_us`) and makes it current.
  // On error the current mesh is kept (see the rule above) and the error says why:
  // FailedPrecondition for timing (skew, out of order), ResourceExhausted when every pooled
  // mesh is still held by readers, otherwise what validation and building report.
  absl::Status Update(const RgbdFrame& frame, const JointAngles& angles, std::int64_t angles_us);

  // The current mesh, or null if there is none or it is older than keep_s at `now_us`.
  std::shared_ptr<const DepthMeshFrame> Current(std::int64_t now_us);

  const RgbdSensor& sensor() const { return builder_.sensor(); }

  // Meshes kept in the pool (for tests: steady state should stay at two or three).
  size_t pool_size() const { return pool_.size(); }
  static constexpr size_t kMaxPool = 4;

 private:
  DepthMeshUpdater(DepthMeshBuilder builder) : builder_(std::move(builder)) {}
  absl::StatusOr<std::shared_ptr<DepthMeshFrame>> FreeSlot();

  std::shared_ptr<EmbreeDevice> device_;
  const MachineModel* machine_ = nullptr;
  DepthMeshBuilder builder_;
  DepthBvhUpdate bvh_ = kDefaultDepthBvhUpdate;
  std::vector<std::shared_ptr<DepthMeshFrame>> pool_;
  std::shared_ptr<DepthMeshFrame> current_;
};

}  // namespace excaview::scene
