// The per-frame occlusion pass (seed 000 §3.1.3): for every dome vertex and every camera that
// sees it, one ray from the camera centre to the vertex against the posed occluder hulls; the
// camera is kept for the vertex only if nothing is hit.
//
// Culling: a vertex can only be hidden if its direction from the camera falls inside the cone
// that one of the posed hull's bounding spheres subtends and it lies beyond the sphere's near
// side. The cones select direction bins, so the vertices far from the arm's silhouette are
// never touched; a selected bin whose own cone (CameraDirectionBins::BinCone) lies wholly
// inside or outside a sphere's cone is taken or dropped without a test per vertex. Surviving
// rays go to Embree in packets of 16.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Geometry>
#include <embree3/rtcore.h>

#include "scene/dome_camera_map.h"
#include "scene/machine_scene.h"

namespace excaview::scene {

struct OcclusionStats {
  std::uint64_t candidate_vertices = 0;  // vertex-camera pairs in the static map
  std::uint64_t rays_cast = 0;           // after culling
  std::uint64_t rays_blocked = 0;
};

// World-space (upper frame) bounding spheres of the moving occluders for one pose.
std::vector<BoundingSphere> PosedOccluderSpheres(const MachineScenes& scenes,
                                                 const std::vector<Eigen::Isometry3d>& upper_from_links);

// Writes the proposed per-vertex camera mask: map.static_mask minus cameras whose ray to the
// vertex hits `occluders` (a committed scene of the moving hulls in the upper frame).
// `mask` is resized to the vertex count; runs in parallel over cameras and bins.
OcclusionStats RunOcclusionPass(const DomeCameraMap& map, RTCScene occluders,
                                const std::vector<BoundingSphere>& spheres,
                                std::vector<CameraMask>* mask);

// The seed's method as a baseline for benchmarks and tests: every vertex-camera pair tested
// against every hull triangle with the ray-plane intersection and three edge tests (Eq. 7-10).
// `triangles` are posed hull triangles in the upper frame, 3 vertices each. The rays are the
// fast pass's (the same ends, below-ground extension included), so the two must agree.
void RunBruteForceOcclusion(const DomeCameraMap& map, const std::vector<Eigen::Vector3f>& triangles,
                            std::vector<CameraMask>* mask);

}  // namespace excaview::scene
