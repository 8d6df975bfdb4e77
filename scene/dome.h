// The dome: the shape the fisheye images are projected onto (seed 000 §3.1.2).
//
// A flat ground disk of radius `ground_radius_m` at z = 0, closed by a spherical wall of radius
// `radius_m` whose centre sits on the swing axis at the height where the sphere meets the disk's
// rim (so the wall rises from the rim without a step; equal radii give a plain hemisphere on its
// base). The mesh lives in the `upper` frame, centred on the swing axis: there it is fixed
// together with the cameras, so everything that depends only on dome and cameras is computed once.
//
// The mesh is a stack of concentric rings (centre point, ground rings, wall rings, apex) zipped
// into triangles. Ground ring spacing grows linearly from `inner_spacing_m` near the machine to
// `outer_ratio` times that at the rim, then the count is scaled to meet `target_vertices`.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace excaview::scene {

struct DomeOptions {
  double ground_radius_m = 15.0;
  double radius_m = 20.0;
  int target_vertices = 100000;
  // Share of the vertices spent on the ground disk: the ground near the machine is where the
  // arm's shadow falls and where accuracy matters.
  double ground_share = 0.8;
  // Ground ring spacing at the rim relative to the centre.
  double outer_ratio = 4.0;
  // Occlusion rays to ground vertices do not stop at the ground plane: they run on until this
  // depth below it. A bucket digging in a pit is below the dome's flat ground, and a ray that
  // ended at z = 0 would let the camera that sees the bucket paint it onto the ground.
  double occlusion_below_ground_m = 1.5;
};

struct DomeMesh {
  DomeOptions options;
  std::vector<Eigen::Vector3f> positions;  // upper frame
  std::vector<std::uint32_t> indices;      // 3 per triangle
  // Vertices [0, num_ground_vertices) lie on the ground (z = 0); triangles
  // [0, num_ground_triangles) are ground triangles.
  std::uint32_t num_ground_vertices = 0;
  std::uint32_t num_ground_triangles = 0;

  size_t num_vertices() const { return positions.size(); }
  size_t num_triangles() const { return indices.size() / 3; }
  bool IsGroundTriangle(std::uint32_t prim) const { return prim < num_ground_triangles; }

  // Validates the options (positive radii, radius >= ground radius, sane vertex count) and builds.
  static absl::StatusOr<DomeMesh> Build(const DomeOptions& options);
};

}  // namespace excaview::scene
