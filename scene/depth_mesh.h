// The depth mesh: one RGB-D frame as a grid of triangles in the upper frame, with vertex colours
// and heights above the ground, and the Embree geometry that makes it traceable.
//
// Grid. Vertices sit on the pixels (i * step, j * step) (centres at +0.5), one per grid cell,
// in row-major order, `cols` x `rows` of them. Each grid quad
//     a = (i, j)   b = (i + 1, j)
//     c = (i, j+1) d = (i + 1, j + 1)
// is split along the a-d diagonal into the triangles (a, c, d) and (a, d, b) (slots 2q and
// 2q + 1 of quad q = j * (cols - 1) + i), wound so that (v1 - v0) x (v2 - v0) faces the sensor.
// A triangle is kept when
//   - all three corners have a return inside the sensor's depth range (a pixel with no return
//     makes a hole of the up to six triangles around its vertex), and
//   - its corners' depths z (along the optical axis) satisfy
//       max z - min z <= jump_abs_m + jump_rel_per_px * step * min z
//     so no triangle bridges a depth discontinuity (an edge of the bucket over the ground, the
//     rim of a pit seen at a grazing angle).
//
// Points. Seed 000 Eq. 13 gives the point in the sensor frame; `upper_from_sensor` (forward
// kinematics at the frame's joint angles and the mounting) puts it in the upper frame, where the
// dome lives. Heights are above the ground plane z = 0, which `upper` shares with `base` (the
// swing turns about the vertical through the base origin), so height is z in either frame.
// `base_from_upper` at the frame's swing angle comes with the mesh for export to `base` and for
// drawing a kept mesh after the machine has swung (UpperNowFromMesh).
//
// Buffers. A DepthMesh keeps its vectors between frames: building into the same mesh with the
// same sensor allocates nothing.
//
// Coarser grids. A view from afar sees the full grid's triangles as slivers about a pixel long:
// a 640 x 480 frame at step 2 is 150 000 triangles, and the rear preset sees them on 17 000
// pixels. Drawing them costs per triangle, not per pixel, so the mesh also
// carries the same frame on grids of every 2nd, 4th and 8th vertex (`coarser[l - 1]` takes
// every 2^l-th), each built by the full grid's rules at its own spacing: its vertices are the
// full grid's, kept where the full grid has a return; its triangles pass the same hole and
// depth-jump tests with the step 2^l times as wide; its colours are the full grid's filtered
// by a [1 2 1] tent per halving (over the neighbours without a depth jump to the vertex), so
// a coarse triangle shows the average of what it stands for instead of one sample of it. Only
// the raster draws them (DepthLayerImage picks one per block of the mesh in the view,
// DepthMeshBlocks); Embree, the export and the dots keep the full grid.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Geometry>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "scene/embree_device.h"
#include "scene/rgbd_sensor.h"

namespace excaview::scene {

// One of DepthMesh's coarser grids (see the header comment).
struct DepthMeshLevel {
  int stride = 1;  // full-grid vertices from one of its vertices to the next
  int cols = 0, rows = 0;
  // Per vertex (cols * rows), as DepthMesh's, and where it sits in the full grid.
  std::vector<Eigen::Vector3f> positions_in_upper;
  std::vector<std::array<std::uint8_t, 3>> rgb;
  std::vector<float> height_m;
  std::vector<float> depth_m;
  std::vector<std::uint8_t> valid;
  std::vector<std::uint32_t> full_vertex;
  std::vector<std::uint32_t> indices;  // kept triangles, 3 of its vertex indices each

  size_t triangle_count() const { return indices.size() / 3; }
};

// The grid cut into blocks of kQuads x kQuads quads of the full grid, so that a view can draw
// each part of the mesh at the grid its distance allows (DepthLayerImage): a mesh seen at a
// slant has its near part large in the view and its far part in slivers, and one grid for all
// of it is either too coarse near or too fine far. Per block: the bounds of its vertices, and
// per grid its kept triangles, in full-grid vertex indices, and those along each of its four
// edges. The edge strips are what a coarser neighbour draws over the seam: the two grids'
// edges along a seam differ (the finer one has vertices between the coarser one's), and a
// strip of the coarser grid laid over the finer block covers the crack between them; both
// stand for the same surface, so where both draw the depth test picks either.
//
// A grid's triangles stay in its own order (row by row of quads, left to right), so a block's
// triangles are one run per row of its quads: the build only marks where the runs start.
struct DepthMeshBlocks {
  static constexpr int kQuads = 16;  // a multiple of the coarsest grid's stride
  // A block's triangles in one grid, and those along its top, bottom, left and right edge (one
  // quad of that grid wide).
  enum Part { kOwn = 0, kTop, kBottom, kLeft, kRight };
  struct Grid {
    int stride = 1;
    int quad_rows = 0;
    // The grid's triangles, 3 full-grid vertex indices each (empty for the full grid, whose
    // own DepthMesh::indices are these).
    std::vector<std::uint32_t> indices;
    // Run r * cols + c (row of quads r, block column c): where its triangles start, in
    // triangles (one more entry: the end), and how many of them at its start (end) lie in the
    // block's first (last) column of quads.
    std::vector<std::uint32_t> run_start;
    std::vector<std::uint8_t> run_first_column, run_last_column;
  };
  int cols = 0, rows = 0;  // blocks per row and per column
  // Per block, upper frame: the box of the valid vertices of its quads (empty: none).
  std::vector<Eigen::AlignedBox3f> bounds;
  std::vector<Grid> grids;  // 0: the full one, l: DepthMesh::coarser[l - 1]
};

struct DepthMesh {
  int cols = 0;  // grid vertices per row
  int rows = 0;
  int step = 1;
  // Per grid vertex (cols * rows). Vertices without a return are marked invalid; their position
  // repeats a nearby valid vertex so that every entry stays finite and close to the surface
  // (Embree bounds degenerate triangles by them).
  std::vector<Eigen::Vector3f> positions_in_upper;
  std::vector<std::array<std::uint8_t, 3>> rgb;
  std::vector<float> height_m;  // above the ground plane
  std::vector<float> depth_m;   // z_D of the pixel, 0 where there is no return
  std::vector<std::uint8_t> valid;
  // Kept triangles, 3 vertex indices each, and each one's grid slot (see the header comment).
  std::vector<std::uint32_t> indices;
  std::vector<std::uint32_t> triangle_slots;
  // Every 2nd, 4th, 8th vertex (fewer when the grid is too small to halve).
  static constexpr int kMaxCoarser = 3;
  std::vector<DepthMeshLevel> coarser;
  DepthMeshBlocks blocks;

  std::int64_t capture_us = 0;
  Eigen::Isometry3d upper_from_sensor = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d base_from_upper = Eigen::Isometry3d::Identity();  // at the frame's swing

  size_t vertex_count() const { return positions_in_upper.size(); }
  size_t triangle_count() const { return indices.size() / 3; }
  size_t max_triangle_count() const { return cols > 1 && rows > 1 ? 2u * (cols - 1) * (rows - 1) : 0u; }
  size_t valid_vertex_count() const;
  // Appends the triangles of `part` of block `block` of `blocks` in grid `grid` (full-grid
  // vertex indices, 3 each) to `out`; returns how many.
  size_t AppendBlock(int grid, int block, DepthMeshBlocks::Part part, std::vector<std::uint32_t>* out) const;

  // Where the mesh belongs in the upper frame at a later swing angle: the ground does not turn
  // with the upper structure, so a mesh kept across frames must turn back by the swing since.
  Eigen::Isometry3d UpperNowFromMesh(double swing_now_rad) const;
  // Vertex positions in `base` (for export); `out` is resized and reused.
  void PositionsInBase(std::vector<Eigen::Vector3f>* out) const;
};

// Turns frames of one sensor into meshes. Holds the per-vertex ray directions of the grid
// (Eq. 13 without the depth), computed once for the sensor's intrinsics and step.
class DepthMeshBuilder {
 public:
  // InvalidArgument if the sensor does not pass ValidateRgbdSensor.
  static absl::StatusOr<DepthMeshBuilder> Create(const RgbdSensor& sensor);

  // Builds `mesh` (its buffers reused) from `frame` with the sensor at `upper_from_sensor` and
  // the upper structure at `base_from_upper`. Errors, with `mesh` left in an unspecified state:
  // a frame that fails ValidateRgbdFrame; no pixel with a return in range ("no returns");
  // returns but no triangle that survives the rules above.
  absl::Status Build(const RgbdFrame& frame, const Eigen::Isometry3d& upper_from_sensor,
                     const Eigen::Isometry3d& base_from_upper, DepthMesh* mesh) const;

  const RgbdSensor& sensor() const { return sensor_; }
  int cols() const { return cols_; }
  int rows() const { return rows_; }

 private:
  DepthMeshBuilder() = default;
  RgbdSensor sensor_;
  int cols_ = 0;
  int rows_ = 0;
  // (x / z, y / z) of grid vertex k's ray in the sensor frame.
  std::vector<Eigen::Vector2f> ray_xy_per_z_;
};

// How the BVH follows a new mesh. Measured by bench/depth_mesh_bench.cc; docs/RGBD.md has the
// numbers and says why the default is the one it is.
enum class DepthBvhUpdate {
  // Every grid slot is a triangle with three vertices of its own, dropped ones degenerate
  // (three times one point): the index buffer never changes, only the vertex buffer, which is
  // what Embree needs to refit the BVH (RTC_BUILD_QUALITY_REFIT) instead of building it.
  kRefit,
  // Only the kept triangles, a new build (RTC_BUILD_QUALITY_LOW) every frame over buffers of
  // fixed capacity whose used count changes.
  kRebuild,
  // No BVH at all, for users that only rasterise the mesh (the daemon's views): refitting one
  // costs more than building the mesh, and nothing would trace it.
  kNone,
};
constexpr DepthBvhUpdate kDefaultDepthBvhUpdate = DepthBvhUpdate::kRefit;

// One Embree scene holding one depth mesh (geometry id 0), to instance into a top-level scene.
// Update changes the scene in place: it must not run while anything traces the scene
// (DepthMeshUpdater keeps a pool of these for that reason).
class DepthMeshGeometry {
 public:
  // Capacity for meshes of up to `max_vertices` grid vertices and `max_triangles` grid slots.
  static absl::StatusOr<std::unique_ptr<DepthMeshGeometry>> Create(std::shared_ptr<EmbreeDevice> device,
                                                                   size_t max_vertices, size_t max_triangles,
                                                                   DepthBvhUpdate mode = kDefaultDepthBvhUpdate);
  ~DepthMeshGeometry();
  DepthMeshGeometry(const DepthMeshGeometry&) = delete;
  DepthMeshGeometry& operator=(const DepthMeshGeometry&) = delete;

  // Copies `mesh` into the geometry's buffers and commits the scene (the mesh may be rebuilt
  // afterwards). OutOfRange if the mesh exceeds the capacity; Embree errors as Internal.
  absl::Status Update(const DepthMesh& mesh);

  RTCScene scene() const { return scene_; }
  DepthBvhUpdate mode() const { return mode_; }
  // The mesh's vertex indices of the triangle a hit reports as `prim_id` (its grid slot in
  // kRefit mode, its place in DepthMesh::indices in kRebuild mode).
  std::array<std::uint32_t, 3> Triangle(unsigned prim_id) const {
    const std::uint32_t* t = triangles_ + 3 * static_cast<size_t>(prim_id);
    return {t[0], t[1], t[2]};
  }
  // Triangles Embree holds: the grid's slots (kRefit) or the kept ones (kRebuild).
  size_t primitive_count() const { return primitive_count_; }

 private:
  DepthMeshGeometry() = default;
  std::shared_ptr<EmbreeDevice> device_;
  DepthBvhUpdate mode_ = kDefaultDepthBvhUpdate;
  RTCScene scene_ = nullptr;
  RTCGeometry geometry_ = nullptr;
  size_t max_vertices_ = 0;
  size_t max_triangles_ = 0;
  size_t primitive_count_ = 0;
  // Vertices: kRefit, Embree's buffer of three per slot; kRebuild, ours, shared with Embree
  // (one spare vertex: Embree reads the last one with a 16-byte load). Triangles: the mesh's
  // vertex indices per primitive, shared with Embree as its index buffer in kRebuild mode.
  std::vector<Eigen::Vector3f> own_vertices_;
  std::vector<std::uint32_t> own_triangles_;
  Eigen::Vector3f* vertices_ = nullptr;
  std::uint32_t* triangles_ = nullptr;
};

}  // namespace excaview::scene
