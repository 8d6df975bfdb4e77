// Embree device and scene handles, owned by RAII wrappers.
//
// One device per process; its error callback turns Embree errors into log lines and a sticky
// error flag, so call sites do not check after every Embree call (Embree's own advice).
// Scenes are shared_ptrs with rtcReleaseScene as deleter: a committed scene is immutable and may
// be read by any number of render threads while the pipeline builds the next one.
#pragma once

#include <atomic>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <embree3/rtcore.h>

#include "absl/status/statusor.h"

namespace excaview::scene {

using ScenePtr = std::shared_ptr<RTCSceneTy>;

// A ray from `origin` along unit `dir` over [tnear, tfar], every other field at its default.
inline RTCRay MakeRay(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float tnear, float tfar) {
  RTCRay ray;
  ray.org_x = origin.x();
  ray.org_y = origin.y();
  ray.org_z = origin.z();
  ray.dir_x = dir.x();
  ray.dir_y = dir.y();
  ray.dir_z = dir.z();
  ray.tnear = tnear;
  ray.tfar = tfar;
  ray.time = 0.0f;
  ray.mask = 0xFFFFFFFF;
  ray.id = 0;
  ray.flags = 0;
  return ray;
}

// The same for rtcIntersect1: an unbounded ray and an empty hit.
inline RTCRayHit MakeRayHit(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir) {
  RTCRayHit rh;
  rh.ray = MakeRay(origin, dir, 0.0f, std::numeric_limits<float>::infinity());
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  return rh;
}

class EmbreeDevice {
 public:
  // `threads` = 0 lets Embree use all cores for BVH builds.
  static absl::StatusOr<std::shared_ptr<EmbreeDevice>> Create(int threads = 0);
  ~EmbreeDevice();
  EmbreeDevice(const EmbreeDevice&) = delete;
  EmbreeDevice& operator=(const EmbreeDevice&) = delete;

  RTCDevice get() const { return device_; }
  // The first error Embree reported since the last call, or OK.
  absl::Status TakeError();

  // A committed scene holding one triangle mesh (geometry id 0). Quality HIGH for meshes that
  // are built once and traced every frame (links, dome).
  ScenePtr MakeTriangleScene(const std::vector<Eigen::Vector3f>& positions,
                             const std::vector<std::uint32_t>& indices,
                             RTCBuildQuality quality = RTC_BUILD_QUALITY_HIGH);

  // A committed scene of several triangle meshes; mesh i gets geometry id i.
  struct MeshRef {
    const std::vector<Eigen::Vector3f>* positions;
    const std::vector<std::uint32_t>* indices;
  };
  ScenePtr MakeTriangleScene(const std::vector<MeshRef>& meshes,
                             RTCBuildQuality quality = RTC_BUILD_QUALITY_HIGH);

  struct Instance {
    RTCScene child;
    Eigen::Isometry3d parent_from_child;
  };
  // A committed top-level scene instancing `instances` in order (instance i gets geometry id
  // i). Built with low quality and the dynamic flag: it holds a handful of instances and is
  // made anew for every pose, which costs microseconds and leaves earlier poses untouched.
  ScenePtr MakeInstanceScene(const std::vector<Instance>& instances);

 private:
  EmbreeDevice() = default;
  static void OnError(void* user, RTCError code, const char* message);
  ScenePtr Wrap(RTCScene scene);

  RTCDevice device_ = nullptr;
  std::atomic<int> error_code_{0};
  std::string error_message_;
};

}  // namespace excaview::scene
