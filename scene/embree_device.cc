#include "scene/embree_device.h"

#include <cstdio>
#include <algorithm>
#include <cstring>
#include <mutex>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {
std::mutex g_error_mutex;
}

absl::StatusOr<std::shared_ptr<EmbreeDevice>> EmbreeDevice::Create(int threads) {
  std::shared_ptr<EmbreeDevice> device(new EmbreeDevice());
  const std::string config = threads > 0 ? absl::StrCat("threads=", threads) : std::string();
  device->device_ = rtcNewDevice(config.empty() ? nullptr : config.c_str());
  if (device->device_ == nullptr) {
    return absl::InternalError(absl::StrCat("Embree device creation failed (error ",
                                            static_cast<int>(rtcGetDeviceError(nullptr)), ")"));
  }
  rtcSetDeviceErrorFunction(device->device_, &EmbreeDevice::OnError, device.get());
  return device;
}

EmbreeDevice::~EmbreeDevice() {
  if (device_ != nullptr) rtcReleaseDevice(device_);
}

void EmbreeDevice::OnError(void* user, RTCError code, const char* message) {
  auto* self = static_cast<EmbreeDevice*>(user);
  std::fprintf(stderr, "embree: error %d: %s\n", static_cast<int>(code), message ? message : "");
  std::lock_guard<std::mutex> lock(g_error_mutex);
  if (self->error_code_.load() == 0) {
    self->error_message_ = message ? message : "";
    self->error_code_.store(static_cast<int>(code));
  }
}

absl::Status EmbreeDevice::TakeError() {
  std::lock_guard<std::mutex> lock(g_error_mutex);
  const int code = error_code_.exchange(0);
  if (code == 0) return absl::OkStatus();
  return absl::InternalError(absl::StrCat("Embree error ", code, ": ", error_message_));
}

ScenePtr EmbreeDevice::Wrap(RTCScene scene) {
  return ScenePtr(scene, [](RTCScene s) {
    if (s != nullptr) rtcReleaseScene(s);
  });
}

ScenePtr EmbreeDevice::MakeTriangleScene(const std::vector<Eigen::Vector3f>& positions,
                                         const std::vector<std::uint32_t>& indices,
                                         RTCBuildQuality quality) {
  return MakeTriangleScene(std::vector<MeshRef>{{&positions, &indices}}, quality);
}

ScenePtr EmbreeDevice::MakeTriangleScene(const std::vector<MeshRef>& meshes, RTCBuildQuality quality) {
  RTCScene scene = rtcNewScene(device_);
  rtcSetSceneBuildQuality(scene, quality);
  for (size_t m = 0; m < meshes.size(); ++m) {
    const std::vector<Eigen::Vector3f>& positions = *meshes[m].positions;
    const std::vector<std::uint32_t>& indices = *meshes[m].indices;
    RTCGeometry geometry = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
    rtcSetGeometryBuildQuality(geometry, quality);
    // Embree-owned buffers: they come with the padding its SIMD loads need.
    auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(
        geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
        std::max<size_t>(positions.size(), 1)));
    for (size_t i = 0; i < positions.size(); ++i) {
      vertices[3 * i + 0] = positions[i].x();
      vertices[3 * i + 1] = positions[i].y();
      vertices[3 * i + 2] = positions[i].z();
    }
    const size_t num_tris = indices.size() / 3;
    auto* tris = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
        geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(std::uint32_t),
        std::max<size_t>(num_tris, 1)));
    if (num_tris == 0) {
      // An empty mesh keeps its geometry id: a single degenerate triangle, which never hits.
      tris[0] = tris[1] = tris[2] = 0;
      if (positions.empty()) vertices[0] = vertices[1] = vertices[2] = 0.0f;
    } else {
      std::memcpy(tris, indices.data(), num_tris * 3 * sizeof(std::uint32_t));
    }
    rtcCommitGeometry(geometry);
    rtcAttachGeometryByID(scene, geometry, static_cast<unsigned>(m));
    rtcReleaseGeometry(geometry);
  }
  rtcCommitScene(scene);
  return Wrap(scene);
}

ScenePtr EmbreeDevice::MakeInstanceScene(const std::vector<Instance>& instances) {
  RTCScene scene = rtcNewScene(device_);
  rtcSetSceneFlags(scene, RTC_SCENE_FLAG_DYNAMIC);
  rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_LOW);
  for (size_t i = 0; i < instances.size(); ++i) {
    RTCGeometry instance = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_INSTANCE);
    rtcSetGeometryInstancedScene(instance, instances[i].child);
    const Eigen::Matrix4f m = instances[i].parent_from_child.matrix().cast<float>();
    // Column-major 4x4, as Eigen stores it.
    rtcSetGeometryTransform(instance, 0, RTC_FORMAT_FLOAT4X4_COLUMN_MAJOR, m.data());
    rtcCommitGeometry(instance);
    rtcAttachGeometryByID(scene, instance, static_cast<unsigned>(i));
    rtcReleaseGeometry(instance);
  }
  rtcCommitScene(scene);
  return Wrap(scene);
}

}  // namespace excaview::scene
