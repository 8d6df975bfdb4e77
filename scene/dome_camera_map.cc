#include "scene/dome_camera_map.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

namespace excaview::scene {

int CameraDirectionBins::PolarBin(float polar_rad) {
  const int b = static_cast<int>(polar_rad * (kPolarBins / static_cast<float>(M_PI)));
  return std::clamp(b, 0, kPolarBins - 1);
}

int CameraDirectionBins::AzimuthBin(float azimuth_rad) {
  // azimuth in [-pi, pi]
  const int b = static_cast<int>((azimuth_rad + static_cast<float>(M_PI)) *
                                 (kAzimuthBins / (2.0f * static_cast<float>(M_PI))));
  return std::clamp(b, 0, kAzimuthBins - 1);
}

DomeCameraMap DomeCameraMap::Build(const DomeMesh& dome, const std::vector<RigCamera>& cameras,
                                   RTCScene static_occluders, float camera_clearance_m) {
  DomeCameraMap map;
  const size_t n = dome.num_vertices();
  map.fov_mask.assign(n, 0);
  map.static_mask.assign(n, 0);
  map.bins.resize(cameras.size());
  map.num_cameras = static_cast<int>(cameras.size());
  map.pixels.assign(n * cameras.size(), VertexPixel{});

  for (size_t c = 0; c < cameras.size(); ++c) {
    map.camera_centers.push_back(cameras[c].upper_from_cam.translation().cast<float>());
  }

  // Per camera, one byte per vertex (no races on shared bytes), merged into the masks below.
  std::vector<std::vector<std::uint8_t>> in_fov(cameras.size(), std::vector<std::uint8_t>(n, 0));
  std::vector<std::vector<std::uint8_t>> unblocked(cameras.size(), std::vector<std::uint8_t>(n, 0));
  for (size_t c = 0; c < cameras.size(); ++c) {
    const Eigen::Isometry3d cam_from_upper = cameras[c].cam_from_upper();
    const calib::CameraModel& model = cameras[c].model;
    const Eigen::Vector3f center = map.camera_centers[c];
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& r) {
      RTCIntersectContext context;
      rtcInitIntersectContext(&context);
      for (size_t v = r.begin(); v != r.end(); ++v) {
        const Eigen::Vector3d p_cam = cam_from_upper * dome.positions[v].cast<double>();
        Eigen::Vector2d pixel;
        if (!model.ImgFromCam(p_cam, &pixel) || !model.InImage(pixel)) continue;
        in_fov[c][v] = 1;
        map.pixels[v * cameras.size() + c] = {static_cast<float>(pixel.x()), static_cast<float>(pixel.y()),
                                              static_cast<float>(std::atan2(p_cam.head<2>().norm(), p_cam.z()))};
        if (static_occluders == nullptr) {
          unblocked[c][v] = 1;
          continue;
        }
        const Eigen::Vector3f to_vertex = dome.positions[v] - center;
        const float dist = to_vertex.norm();
        const Eigen::Vector3f dir = to_vertex / dist;
        RTCRay ray = MakeRay(center, dir, camera_clearance_m, dist * (1.0f - 1e-4f));
        rtcOccluded1(static_occluders, &context, &ray);
        if (ray.tfar >= 0.0f) unblocked[c][v] = 1;
      }
    });
  }

  for (size_t c = 0; c < cameras.size(); ++c) {
    const CameraMask bit = static_cast<CameraMask>(1u << c);
    for (size_t v = 0; v < n; ++v) {
      if (in_fov[c][v]) map.fov_mask[v] |= bit;
      if (unblocked[c][v]) map.static_mask[v] |= bit;
    }
  }

  // Direction bins of the vertices each camera keeps after the static pass.
  constexpr int kBins = CameraDirectionBins::kPolarBins * CameraDirectionBins::kAzimuthBins;
  for (size_t c = 0; c < cameras.size(); ++c) {
    CameraDirectionBins& bins = map.bins[c];
    const Eigen::Vector3f center = map.camera_centers[c];
    std::vector<std::uint32_t> bin_of(n, std::numeric_limits<std::uint32_t>::max());
    std::vector<std::uint32_t> count(kBins + 1, 0);
    for (size_t v = 0; v < n; ++v) {
      if (!unblocked[c][v]) continue;
      const Eigen::Vector3f d = (dome.positions[v] - center).normalized();
      const int b = CameraDirectionBins::PolarBin(std::acos(std::clamp(d.z(), -1.0f, 1.0f))) *
                        CameraDirectionBins::kAzimuthBins +
                    CameraDirectionBins::AzimuthBin(std::atan2(d.y(), d.x()));
      bin_of[v] = static_cast<std::uint32_t>(b);
      ++count[b + 1];
    }
    for (int b = 0; b < kBins; ++b) count[b + 1] += count[b];
    bins.bin_start = count;
    const std::uint32_t total = count[kBins];
    bins.vertex.resize(total);
    bins.direction.resize(total);
    bins.ray_length.resize(total);
    const float below = static_cast<float>(std::max(0.0, dome.options.occlusion_below_ground_m));
    std::vector<std::uint32_t> cursor(count.begin(), count.end() - 1);
    for (size_t v = 0; v < n; ++v) {
      if (bin_of[v] == std::numeric_limits<std::uint32_t>::max()) continue;
      const std::uint32_t slot = cursor[bin_of[v]]++;
      const Eigen::Vector3f to_vertex = dome.positions[v] - center;
      const float distance = to_vertex.norm();
      const Eigen::Vector3f dir = to_vertex / distance;
      float length = distance;
      if (v < dome.num_ground_vertices && dir.z() < -1e-3f) {
        // On below the ground, but not farther than 3 m past the vertex at grazing angles.
        length += std::min(below / -dir.z(), 3.0f * (below > 0.0f));
      }
      bins.vertex[slot] = static_cast<std::uint32_t>(v);
      bins.direction[slot] = dir;
      bins.ray_length[slot] = length;
    }
    bins.bin_cone.assign(kBins, {});
    for (int b = 0; b < kBins; ++b) {
      const std::uint32_t first = bins.bin_start[b], last = bins.bin_start[b + 1];
      if (first == last) continue;
      CameraDirectionBins::BinCone& cone = bins.bin_cone[b];
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      float shortest = std::numeric_limits<float>::max();
      for (std::uint32_t i = first; i < last; ++i) {
        sum += bins.direction[i].cast<double>();
        shortest = std::min(shortest, bins.ray_length[i]);
      }
      const Eigen::Vector3d axis = sum.normalized();
      double widest = 0.0;
      for (std::uint32_t i = first; i < last; ++i) {
        widest = std::max(widest, std::acos(std::clamp(axis.dot(bins.direction[i].cast<double>()), -1.0, 1.0)));
      }
      // A bin spans about 2 degrees; the slack (1e-3 rad) covers float rounding in the pass's
      // cosines, so that a bin it calls outside a cone has no vertex in the cone.
      widest = std::min(widest + 1e-3, M_PI);
      cone.axis = axis.cast<float>();
      cone.cos_radius = static_cast<float>(std::cos(widest));
      cone.sin_radius = static_cast<float>(std::sin(widest));
      cone.min_ray_length = shortest;
    }
  }
  return map;
}

}  // namespace excaview::scene
