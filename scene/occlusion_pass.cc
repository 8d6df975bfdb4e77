#include "scene/occlusion_pass.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

namespace excaview::scene {
namespace {

using Bins = CameraDirectionBins;

struct Cone {
  Eigen::Vector3f axis;  // unit
  float cos_half_angle, sin_half_angle;
  float near_distance;   // distance from the camera to the sphere's near side
  bool contains_camera;
};

// Marks the direction bins a cone can touch with the cone's bit (polar range, then azimuth
// half-width asin(sin(a) / sin(polar)); a cone over a pole takes every azimuth). A vertex is then
// tested only against the cones whose bits its bin carries.
void MarkBins(const Cone& cone, float half_angle, std::uint64_t bit, std::vector<std::uint64_t>* flags) {
  if (cone.contains_camera) {
    for (std::uint64_t& f : *flags) f |= bit;
    return;
  }
  const float polar = std::acos(std::clamp(cone.axis.z(), -1.0f, 1.0f));
  const float azimuth = std::atan2(cone.axis.y(), cone.axis.x());
  // Half a bin of slack on each side: bins are indexed by truncation.
  const float pad = static_cast<float>(M_PI) / Bins::kPolarBins;
  const float p0 = polar - half_angle - pad;
  const float p1 = polar + half_angle + pad;
  const int b0 = Bins::PolarBin(std::max(p0, 0.0f));
  const int b1 = Bins::PolarBin(std::min(p1, static_cast<float>(M_PI)));
  bool all_azimuths = p0 <= 0.0f || p1 >= static_cast<float>(M_PI);
  float dphi = 0.0f;
  if (!all_azimuths) {
    const float s = std::sin(half_angle) / std::min(std::sin(std::max(p0, 0.0f)), std::sin(std::min(p1, static_cast<float>(M_PI))));
    if (s >= 1.0f) all_azimuths = true; else dphi = std::asin(s) + 2.0f * static_cast<float>(M_PI) / Bins::kAzimuthBins;
  }
  for (int pb = b0; pb <= b1; ++pb) {
    std::uint64_t* row = flags->data() + pb * Bins::kAzimuthBins;
    if (all_azimuths) {
      for (int a = 0; a < Bins::kAzimuthBins; ++a) row[a] |= bit;
      continue;
    }
    const int a0 = static_cast<int>(std::floor((azimuth - dphi + static_cast<float>(M_PI)) *
                                               (Bins::kAzimuthBins / (2.0f * static_cast<float>(M_PI)))));
    const int a1 = static_cast<int>(std::floor((azimuth + dphi + static_cast<float>(M_PI)) *
                                               (Bins::kAzimuthBins / (2.0f * static_cast<float>(M_PI)))));
    for (int a = a0; a <= a1; ++a) row[((a % Bins::kAzimuthBins) + Bins::kAzimuthBins) % Bins::kAzimuthBins] |= bit;
  }
}

// Casts the queued rays as one packet of up to 16 and appends the blocked vertices.
struct PacketCaster {
  RTCScene scene;
  RTCIntersectContext context;
  RTCRay16 packet;
  alignas(64) int valid[16];  // Embree requires the valid mask aligned like the packet
  std::uint32_t vertex[16];
  int size = 0;
  std::vector<std::uint32_t>* blocked;
  std::uint64_t cast = 0;

  void Add(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float tfar, std::uint32_t v) {
    packet.org_x[size] = origin.x();
    packet.org_y[size] = origin.y();
    packet.org_z[size] = origin.z();
    packet.dir_x[size] = dir.x();
    packet.dir_y[size] = dir.y();
    packet.dir_z[size] = dir.z();
    packet.tnear[size] = 0.0f;
    packet.tfar[size] = tfar;
    packet.time[size] = 0.0f;
    packet.mask[size] = 0xFFFFFFFF;
    packet.id[size] = 0;
    packet.flags[size] = 0;
    vertex[size] = v;
    ++size;
    if (size == 16) Flush();
  }
  void Flush() {
    if (size == 0) return;
    for (int i = 0; i < 16; ++i) valid[i] = i < size ? -1 : 0;
    rtcOccluded16(valid, scene, &context, &packet);
    for (int i = 0; i < size; ++i) {
      if (packet.tfar[i] < 0.0f) blocked->push_back(vertex[i]);
    }
    cast += size;
    size = 0;
  }
};

}  // namespace

std::vector<BoundingSphere> PosedOccluderSpheres(const MachineScenes& scenes,
                                                 const std::vector<Eigen::Isometry3d>& upper_from_links) {
  return scenes.PosedSpheres(upper_from_links, MachineScenes::Representation::kOccluder, /*moving_only=*/true);
}

OcclusionStats RunOcclusionPass(const DomeCameraMap& map, RTCScene occluders,
                                const std::vector<BoundingSphere>& spheres,
                                std::vector<CameraMask>* mask) {
  const size_t num_cameras = map.bins.size();
  *mask = map.static_mask;
  OcclusionStats stats;
  std::vector<std::vector<std::uint32_t>> blocked(num_cameras);
  std::vector<std::uint64_t> cast(num_cameras, 0);

  tbb::parallel_for(size_t{0}, num_cameras, [&](size_t c) {
    const Bins& bins = map.bins[c];
    const Eigen::Vector3f center = map.camera_centers[c];
    std::vector<Cone> cones;
    std::vector<std::uint64_t> flags(Bins::kPolarBins * Bins::kAzimuthBins, 0);
    for (size_t k = 0; k < spheres.size(); ++k) {
      const BoundingSphere& s = spheres[k];
      const Eigen::Vector3f d = s.center - center;
      const float dist = d.norm();
      Cone cone;
      cone.contains_camera = dist <= s.radius;
      const float half_angle = cone.contains_camera ? static_cast<float>(M_PI) : std::asin(s.radius / dist);
      cone.axis = cone.contains_camera ? Eigen::Vector3f::UnitZ() : Eigen::Vector3f(d / dist);
      cone.cos_half_angle = std::cos(half_angle);
      cone.sin_half_angle = std::sin(half_angle);
      cone.near_distance = dist - s.radius;
      cones.push_back(cone);
      // Past 64 spheres the last bit stands for all the rest.
      MarkBins(cone, half_angle, std::uint64_t{1} << std::min<size_t>(k, 63), &flags);
    }

    PacketCaster caster;
    caster.scene = occluders;
    rtcInitIntersectContext(&caster.context);
    caster.blocked = &blocked[c];
    // Per bin, each cone whose bits it carries either misses the bin's own cone (dropped),
    // holds it whole (then only the ray's length decides: past the nearest such sphere's near
    // side, a candidate), or crosses it (its test goes vertex by vertex).
    std::vector<const Cone*> crossing;
    crossing.reserve(cones.size());
    for (size_t b = 0; b < flags.size(); ++b) {
      const std::uint32_t first_vertex = bins.bin_start[b], end_vertex = bins.bin_start[b + 1];
      if (!flags[b] || first_vertex == end_vertex) continue;
      const Bins::BinCone& bin = bins.bin_cone[b];
      float inside_near = std::numeric_limits<float>::infinity();
      crossing.clear();
      // Done as soon as a cone holds the bin and every ray of it reaches past its sphere.
      bool all = false;
      for (std::uint64_t bits = flags[b]; bits != 0 && !all; bits &= bits - 1) {
        const int first = __builtin_ctzll(bits);
        // Bit 63 stands for every sphere from 63 on.
        const size_t last = first == 63 ? cones.size() : static_cast<size_t>(first) + 1;
        for (size_t k = static_cast<size_t>(first); k < last && !all; ++k) {
          const Cone& cone = cones[k];
          if (cone.contains_camera) {
            all = true;
            break;
          }
          // The angle between the axes against the sum and the difference of the two cones'
          // half angles, by their cosines (the sphere's cone is at most a hemisphere; the bin's
          // under a right angle, so the sum stays under 180 degrees).
          const float cos_between = bin.axis.dot(cone.axis);
          if (bin.cos_radius > 0.0f &&
              cos_between < cone.cos_half_angle * bin.cos_radius - cone.sin_half_angle * bin.sin_radius)
            continue;
          if (cone.cos_half_angle <= bin.cos_radius &&
              cos_between >= cone.cos_half_angle * bin.cos_radius + cone.sin_half_angle * bin.sin_radius) {
            inside_near = std::min(inside_near, cone.near_distance);
            all = bin.min_ray_length > inside_near;
            continue;
          }
          crossing.push_back(&cone);
        }
      }
      if (!all && crossing.empty() && inside_near == std::numeric_limits<float>::infinity()) continue;
      for (std::uint32_t i = first_vertex; i < end_vertex; ++i) {
        const Eigen::Vector3f& dir = bins.direction[i];
        const float dist = bins.ray_length[i];
        bool candidate = all || dist > inside_near;
        for (size_t k = 0; k < crossing.size() && !candidate; ++k) {
          const Cone& cone = *crossing[k];
          candidate = dist > cone.near_distance && dir.dot(cone.axis) >= cone.cos_half_angle;
        }
        if (candidate) caster.Add(center, dir, dist * (1.0f - 1e-4f), bins.vertex[i]);
      }
    }
    caster.Flush();
    cast[c] = caster.cast;
  });

  for (size_t c = 0; c < num_cameras; ++c) {
    const CameraMask clear = static_cast<CameraMask>(~(1u << c));
    for (std::uint32_t v : blocked[c]) (*mask)[v] &= clear;
    stats.candidate_vertices += map.bins[c].vertex.size();
    stats.rays_cast += cast[c];
    stats.rays_blocked += blocked[c].size();
  }
  return stats;
}

void RunBruteForceOcclusion(const DomeCameraMap& map, const std::vector<Eigen::Vector3f>& triangles,
                            std::vector<CameraMask>* mask) {
  *mask = map.static_mask;
  for (size_t c = 0; c < map.camera_centers.size(); ++c) {
    const Bins& bins = map.bins[c];
    const CameraMask clear = static_cast<CameraMask>(~(1u << c));
    const Eigen::Vector3f origin = map.camera_centers[c];
    const size_t n = bins.vertex.size();
    // Each entry writes only its own vertex's byte for this camera: no two threads share one.
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024), [&](const tbb::blocked_range<size_t>& r) {
      for (size_t i = r.begin(); i != r.end(); ++i) {
        // In camera-centred coordinates the ray runs from 0 to p (the same end as the fast pass).
        const Eigen::Vector3f p = bins.direction[i] * (bins.ray_length[i] * (1.0f - 1e-4f));
        for (size_t t = 0; t + 2 < triangles.size(); t += 3) {
          const Eigen::Vector3f a = triangles[t] - origin;
          const Eigen::Vector3f b = triangles[t + 1] - origin;
          const Eigen::Vector3f cc = triangles[t + 2] - origin;
          const Eigen::Vector3f normal = (b - a).cross(cc - a);
          // Eq. 7: q = s p with s = (-a.n) / ((-a.n) + (p - a).n) = (a.n) / (p.n).
          const float denom = p.dot(normal);
          if (denom == 0.0f) continue;
          const float s = a.dot(normal) / denom;
          if (s <= 0.0f || s >= 1.0f) continue;  // the plane is not between camera and ray end
          const Eigen::Vector3f q = s * p;
          // Eq. 8-10: q is inside when the three edge tests share one sign.
          const float e0 = (b - a).cross(q - a).dot(normal);
          const float e1 = (cc - b).cross(q - b).dot(normal);
          const float e2 = (a - cc).cross(q - cc).dot(normal);
          if ((e0 >= 0 && e1 >= 0 && e2 >= 0) || (e0 <= 0 && e1 <= 0 && e2 <= 0)) {
            (*mask)[bins.vertex[i]] &= clear;
            break;
          }
        }
      }
    });
  }
}

}  // namespace excaview::scene
