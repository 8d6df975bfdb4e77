// What each camera can see of the dome when nothing moves: computed once per rig.
//
// In the upper frame the dome and the cameras are fixed, so whether a camera images a dome
// vertex (inside its field of view and image), and whether the parts of the machine that never
// move relative to the cameras (the upper structure itself) hide it, never changes. Per frame
// the occlusion pass only asks about the moving links, and only for the vertices this map
// lists for a camera, sorted into direction bins for culling.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Geometry>

#include "scene/dome.h"
#include "scene/embree_device.h"
#include "scene/rig.h"

namespace excaview::scene {

using CameraMask = std::uint8_t;  // bit c: camera c

// Direction bins around one camera: polar angle from the upper frame's +z and azimuth, on a
// regular grid. Vertices of a bin are stored contiguously with their unit direction and distance.
struct CameraDirectionBins {
  static constexpr int kPolarBins = 90;
  static constexpr int kAzimuthBins = 180;
  std::vector<std::uint32_t> bin_start;   // kPolarBins * kAzimuthBins + 1 offsets
  std::vector<std::uint32_t> vertex;      // dome vertex id
  std::vector<Eigen::Vector3f> direction; // unit, camera centre -> vertex, upper frame
  // Length of the occlusion ray: camera centre to the vertex, and for ground vertices on to
  // DomeOptions::occlusion_below_ground_m below the ground.
  std::vector<float> ray_length;
  // Per bin, a cone around its vertices' directions (a unit axis and the cosine and sine of
  // the widest angle from it to one of them, a little wider for rounding) and its shortest
  // ray: the occlusion pass can then take or drop a bin whole when it lies wholly inside or
  // outside an occluder's cone, testing vertex by vertex only where the cones' edges cross it.
  struct BinCone {
    Eigen::Vector3f axis = Eigen::Vector3f::UnitZ();
    float cos_radius = 1.0f, sin_radius = 0.0f;
    float min_ray_length = 0.0f;
  };
  std::vector<BinCone> bin_cone;  // kPolarBins * kAzimuthBins; meaningful for bins with vertices

  static int PolarBin(float polar_rad);
  static int AzimuthBin(float azimuth_rad);
};

struct DomeCameraMap {
  // Where a dome vertex lands in a camera: the dome's texture coordinates (seed 000 maps each
  // vertex into the images; a point inside a triangle interpolates its vertices).
  struct VertexPixel {
    float u = 0.0f, v = 0.0f;  // level 0 pixel
    float incidence = 0.0f;    // radians off the optical axis (seed 000 Eq. 4)
  };
  int num_cameras = 0;
  // [vertex * num_cameras + camera]; meaningful where fov_mask has the camera's bit.
  std::vector<VertexPixel> pixels;
  const VertexPixel& Pixel(std::uint32_t vertex, int camera) const {
    return pixels[static_cast<size_t>(vertex) * num_cameras + camera];
  }

  std::vector<CameraMask> fov_mask;     // per vertex: camera images it (conventional mode)
  std::vector<CameraMask> static_mask;  // fov_mask minus what the fixed links hide
  std::vector<Eigen::Vector3f> camera_centers;  // upper frame
  std::vector<CameraDirectionBins> bins;        // per camera, vertices of static_mask only

  // `static_occluders`: the links fixed in upper, as a committed scene in the upper frame (may
  // be null). Rays start `camera_clearance_m` from the camera so that a camera bolted onto the
  // body does not hit its own mount.
  static DomeCameraMap Build(const DomeMesh& dome, const std::vector<RigCamera>& cameras,
                             RTCScene static_occluders, float camera_clearance_m = 0.05f);
};

}  // namespace excaview::scene
